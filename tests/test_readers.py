"""Readers and writers on generated files: layouts, options, round trips and chunked reading."""

from __future__ import annotations

import struct
import warnings

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from siamevent.errors import EventFormatError
from siamevent.events.container import TONIC_DTYPE, EventStream
from siamevent.events.formats.common import TruncatedFileWarning
from siamevent.events.hdf5 import read_hdf5_time_range
from siamevent.events.io import describe_events, iter_event_chunks, read_events, write_events

HYPOTHESIS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def make_stream(n=500, width=64, height=48, seed=0, t0=1_000):
    rng = np.random.default_rng(seed)
    t = t0 + np.sort(rng.integers(0, 20_000, n))
    return EventStream.from_arrays(
        rng.integers(0, width, n), rng.integers(0, height, n), t, rng.integers(0, 2, n), width, height
    )


def assert_same(a: EventStream, b: EventStream):
    assert a.sensor_size == b.sensor_size
    np.testing.assert_array_equal(a.events, b.events)


@st.composite
def streams(draw):
    width = draw(st.integers(1, 400))
    height = draw(st.integers(1, 300))
    n = draw(st.integers(0, 150))
    x = draw(st.lists(st.integers(0, width - 1), min_size=n, max_size=n))
    y = draw(st.lists(st.integers(0, height - 1), min_size=n, max_size=n))
    p = draw(st.lists(st.integers(0, 1), min_size=n, max_size=n))
    start = draw(st.integers(-(10**12), 10**15))
    steps = draw(st.lists(st.integers(0, 5_000), min_size=n, max_size=n))
    t = start + np.cumsum(np.array(steps, dtype=np.int64))
    return EventStream.from_arrays(x, y, t, p, width, height)


# ------------------------------------------------------------- round trips
@HYPOTHESIS
@given(stream=streams(), suffix=st.sampled_from([".h5", ".npz", ".txt"]))
def test_write_read_round_trip_keeps_every_event(tmp_path, stream, suffix):
    path = tmp_path / f"events{suffix}"
    write_events(stream, path)
    assert_same(read_events(path), stream)


@HYPOTHESIS
@given(stream=streams(), chunk_size=st.integers(1, 60), suffix=st.sampled_from([".h5", ".npz", ".txt"]))
def test_chunks_concatenate_to_the_full_read(tmp_path, stream, chunk_size, suffix):
    path = tmp_path / f"events{suffix}"
    write_events(stream, path)
    chunks = list(iter_event_chunks(path, chunk_size))
    assert all(len(c) <= chunk_size for c in chunks)
    assert sum(len(c) for c in chunks) == len(stream)
    if chunks:
        assert_same(EventStream.concatenate(chunks), read_events(path))


@HYPOTHESIS
@given(stream=streams(), chunk_size=st.integers(1, 60))
def test_structured_numpy_files_stream_in_chunks(tmp_path, stream, chunk_size):
    """A tonic-style .npy and an .npz holding one structured array are read chunk by chunk."""
    structured = np.rec.fromarrays([stream.x, stream.y, stream.t, stream.p], names="x,y,t,p")
    np.save(tmp_path / "e.npy", structured)
    np.savez_compressed(tmp_path / "e.npz", events=structured)
    for path in (tmp_path / "e.npy", tmp_path / "e.npz"):
        chunks = list(iter_event_chunks(path, chunk_size))
        whole = read_events(path)
        assert all(len(c) <= chunk_size for c in chunks)
        assert all((c.width, c.height) == (whole.width, whole.height) for c in chunks)
        assert_same(EventStream.concatenate(chunks), whole)


def test_truncated_numpy_files_fail_when_streamed_as_when_read(tmp_path):
    stream = make_stream()
    structured = np.rec.fromarrays([stream.x, stream.y, stream.t, stream.p], names="x,y,t,p")
    np.save(tmp_path / "e.npy", structured)
    data = (tmp_path / "e.npy").read_bytes()
    (tmp_path / "cut.npy").write_bytes(data[: len(data) - 7])
    with pytest.raises(EventFormatError, match="cut.npy"):
        read_events(tmp_path / "cut.npy")
    with pytest.raises(EventFormatError, match="cut.npy: .*truncated"):
        list(iter_event_chunks(tmp_path / "cut.npy", 3))
    write_events(stream, tmp_path / "e.npz")
    data = (tmp_path / "e.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(EventFormatError, match="cut.npz"):
        list(iter_event_chunks(tmp_path / "cut.npz", 3))


def test_write_is_atomic_and_leaves_no_temp_files(tmp_path):
    write_events(make_stream(), tmp_path / "a.h5")
    write_events(make_stream(), tmp_path / "a.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.h5", "a.npz"]


# ------------------------------------------------------------------ HDF5
def test_hdf5_layout_matches_the_contract(tmp_path):
    stream = make_stream(t0=123_456)
    write_events(stream, tmp_path / "e.h5")
    with h5py.File(tmp_path / "e.h5") as h5:
        assert h5.attrs["format"] == "siamevent"
        assert (h5.attrs["width"], h5.attrs["height"]) == (64, 48)
        assert {k: h5["events"][k].dtype for k in "xytp"} == {
            "x": np.uint16, "y": np.uint16, "t": np.int64, "p": np.uint8
        }
        assert h5["events/t"].chunks is not None and h5["events/t"].compression == "gzip"
        origin = int(h5.attrs["ms_to_idx_origin_us"])
        ms_to_idx = h5["ms_to_idx"][:]
    assert origin == 123_000
    expected = np.searchsorted(stream.t, origin + 1000 * np.arange(len(ms_to_idx)), "left")
    np.testing.assert_array_equal(ms_to_idx, expected)
    assert ms_to_idx[-1] == len(stream) and stream.t_last < origin + 1000 * (len(ms_to_idx) - 1)


@pytest.mark.parametrize("t0,t1", [(0, 10**9), (5_000, 9_500), (7_250, 7_251), (30_000, 40_000), (4_000, 4_000)])
def test_hdf5_time_range_read_equals_slice_time(tmp_path, t0, t1):
    stream = make_stream(n=2_000)
    write_events(stream, tmp_path / "e.h5")
    assert_same(read_hdf5_time_range(tmp_path / "e.h5", t0, t1), stream.slice_time(t0, t1))


def write_dsec(path, stream, t_offset, with_size=False):
    with h5py.File(path, "w") as h5:
        for name, dtype in (("x", "u2"), ("y", "u2"), ("p", "u1")):
            h5.create_dataset(f"events/{name}", data=stream.events[name].astype(dtype))
        h5.create_dataset("events/t", data=(stream.t - t_offset).astype(np.uint32))
        h5.create_dataset("t_offset", data=np.int64(t_offset))
        rel = stream.t - t_offset
        h5.create_dataset("ms_to_idx", data=np.searchsorted(rel, 1000 * np.arange(rel[-1] // 1000 + 2)).astype("u8"))
        if with_size:
            h5.attrs["width"], h5.attrs["height"] = stream.width, stream.height


def test_dsec_file_reads_with_t_offset_and_sensor_size_options(tmp_path):
    stream = make_stream(t0=50_000_000_000)
    write_dsec(tmp_path / "dsec.h5", stream, t_offset=49_999_990_000)
    default = read_events(tmp_path / "dsec.h5")
    np.testing.assert_array_equal(default.t, stream.t)
    assert default.sensor_size == (int(stream.x.max()) + 1, int(stream.y.max()) + 1)
    assert_same(read_events(tmp_path / "dsec.h5", width=64, height=48), stream)
    sliced = read_hdf5_time_range(tmp_path / "dsec.h5", stream.t[100], stream.t[300], width=64, height=48)
    assert_same(sliced, stream.slice_time(stream.t[100], stream.t[300]))
    write_dsec(tmp_path / "sized.h5", stream, t_offset=int(stream.t[0]), with_size=True)
    assert read_events(tmp_path / "sized.h5").sensor_size == (64, 48)


def test_sequence_directory_reads_its_events_h5(tmp_path):
    stream = make_stream()
    write_events(stream, tmp_path / "seq" / "events.h5")
    (tmp_path / "seq" / "meta.json").write_text('{"width": 64, "height": 48}')
    assert_same(read_events(tmp_path / "seq"), stream)


# ------------------------------------------------------------------ text
RPG_LINES = "0.000000 3 4 1\n0.000008 5 6 0\n0.000030 7 8 1\n"


def test_text_default_is_rpg_seconds(tmp_path):
    (tmp_path / "e.txt").write_text(RPG_LINES)
    stream = read_events(tmp_path / "e.txt")
    np.testing.assert_array_equal(stream.t, [0, 8, 30])
    np.testing.assert_array_equal(stream.x, [3, 5, 7])
    assert stream.sensor_size == (8, 9)


def test_text_columns_and_time_unit_override(tmp_path):
    (tmp_path / "e.csv").write_text("3,4,1,1500\n5,6,-1,2500\n")
    stream = read_events(tmp_path / "e.csv", columns="x,y,p,t", t_unit="ms", width=10, height=10)
    np.testing.assert_array_equal(stream.t, [1_500_000, 2_500_000])
    np.testing.assert_array_equal(stream.p, [1, 0])
    assert stream.sensor_size == (10, 10)
    (tmp_path / "skip.txt").write_text("1000 9 3 4 1\n2000 9 5 6 0\n")
    skipped = read_events(tmp_path / "skip.txt", columns="t,_,x,y,p", t_unit="ns")
    np.testing.assert_array_equal(skipped.t, [1, 2])
    np.testing.assert_array_equal(skipped.y, [4, 6])


def test_text_header_row_and_size_comment(tmp_path):
    (tmp_path / "e.csv").write_text("# width=20 height=10\ntimestamp,x,y,polarity\n7,1,2,1\n9,3,4,0\n")
    stream = read_events(tmp_path / "e.csv", t_unit="us")
    np.testing.assert_array_equal(stream.t, [7, 9])
    assert stream.sensor_size == (20, 10)


def test_text_written_in_microseconds_reads_back(tmp_path):
    from siamevent.events.formats.text import write_text

    stream = make_stream()
    write_text(stream, tmp_path / "us.txt", t_unit="us")
    assert_same(read_events(tmp_path / "us.txt"), stream)


# ----------------------------------------------------------------- NumPy
def test_npy_with_tonic_dtype_and_npz_variants(tmp_path):
    stream = make_stream()
    tonic = np.zeros(len(stream), dtype=TONIC_DTYPE)
    for name in "xytp":
        tonic[name] = stream.events[name]
    np.save(tmp_path / "tonic.npy", tonic)
    assert_same(read_events(tmp_path / "tonic.npy", width=64, height=48), stream)
    np.savez(tmp_path / "structured.npz", events=tonic, sensor_size=np.array([64, 48, 2]))
    assert_same(read_events(tmp_path / "structured.npz"), stream)
    np.savez(tmp_path / "fields.npz", x=stream.x, y=stream.y, t=stream.t, p=stream.p.astype(np.int8) * 2 - 1)
    fields = read_events(tmp_path / "fields.npz", width=64, height=48)
    assert_same(fields, stream)


# ---------------------------------------------------------------- AEDAT 2
def aedat2_bytes(x, y, t, p, chip="ch.unizh.ini.jaer.chip.retina.DVS128"):
    header = b"#!AER-DAT2.0\r\n# AEChip: " + chip.encode() + b"\r\n#End Of ASCII Header\r\n"
    records = b"".join(
        struct.pack(">II", ((127 - xi) << 1) | (yi << 8) | pi, ti) for xi, yi, ti, pi in zip(x, y, t, p)
    )
    return header + records


def test_aedat2_address_layout_and_timestamp_wrap(tmp_path):
    t = [2**32 - 20, 2**32 - 5, 3, 10]
    (tmp_path / "e.aedat").write_bytes(aedat2_bytes([0, 127, 5, 64], [0, 127, 9, 1], t, [1, 0, 1, 0]))
    stream = read_events(tmp_path / "e.aedat")
    np.testing.assert_array_equal(stream.x, [0, 127, 5, 64])
    np.testing.assert_array_equal(stream.y, [0, 127, 9, 1])
    np.testing.assert_array_equal(stream.p, [1, 0, 1, 0])
    np.testing.assert_array_equal(stream.t, [2**32 - 20, 2**32 - 5, 2**32 + 3, 2**32 + 10])
    assert stream.sensor_size == (128, 128)
    chunks = list(iter_event_chunks(tmp_path / "e.aedat", 3))
    assert [len(c) for c in chunks] == [3, 1]
    assert_same(EventStream.concatenate(chunks), stream)


def test_aedat2_truncated_record_decodes_prefix_with_warning(tmp_path):
    data = aedat2_bytes([1, 2], [3, 4], [10, 20], [1, 0])
    (tmp_path / "cut.aedat").write_bytes(data[:-3])
    with pytest.warns(TruncatedFileWarning, match="cut.aedat"):
        stream = read_events(tmp_path / "cut.aedat")
    np.testing.assert_array_equal(stream.t, [10])


# ------------------------------------------------- real files, chunked
@pytest.mark.parametrize(
    "relative",
    ["aedat4/tonic_sample.aedat4", "evt3/expelliarmus_evt3_sample.raw", "es/faery_dvs.es", "dat/tonic_sample_ncars.dat"],
)
def test_streaming_formats_chunk_to_the_full_read(shared_data, relative):
    path = shared_data / "events" / relative
    full = read_events(path)
    chunk_size = max(len(full) // 4, 1)
    chunks = list(iter_event_chunks(path, chunk_size))
    assert len(chunks) >= 4
    assert all(len(c) <= chunk_size + 12 for c in chunks)  # EVT 3.0 vectors may overshoot by 12
    assert_same(EventStream.concatenate(chunks), full)


def test_describe_matches_summary_of_full_read(tmp_path):
    stream = make_stream()
    write_events(stream, tmp_path / "e.h5")
    info = describe_events(tmp_path / "e.h5", chunk_size=97)
    assert {k: info[k] for k in stream.summary()} == stream.summary()
    assert info["sum_t_minus_first"] == int((stream.t - stream.t[0]).sum())


def test_a_cut_event_stream_file_warns_and_keeps_its_whole_events(shared_data, tmp_path):
    from siamevent.events.formats.eventstream import EVENTS_START, _record_end

    data = (shared_data / "events" / "es" / "faery_dvs.es").read_bytes()
    whole = read_events(shared_data / "events" / "es" / "faery_dvs.es")
    (tmp_path / "cut.es").write_bytes(data[:-2])  # inside the last 5-byte event
    with pytest.warns(TruncatedFileWarning, match="cut.es: the file ends inside an event record"):
        cut = read_events(tmp_path / "cut.es")
    assert_same(cut, EventStream(whole.events[:-1], whole.width, whole.height))
    with pytest.warns(TruncatedFileWarning, match="cut.es"):
        assert sum(len(c) for c in iter_event_chunks(tmp_path / "cut.es", 10_000)) == len(whole) - 1
    (tmp_path / "boundary.es").write_bytes(data[:-5])  # a whole event less: nothing to tell
    with warnings.catch_warnings():
        warnings.simplefilter("error", TruncatedFileWarning)
        assert len(read_events(tmp_path / "boundary.es")) == len(whole) - 1
    # the state machines: DVS overflow 0xFF and reset 0xFE stand alone; ATIS 0b111111xx does
    header = bytes(EVENTS_START)
    dvs = np.frombuffer(header + bytes([0xFF, 0xFE, 0x10, 1, 0, 2, 0]), dtype=np.uint8)
    assert _record_end(dvs, EVENTS_START, False) == len(dvs)
    assert _record_end(dvs[:-1], EVENTS_START, False) > len(dvs) - 1
    atis = np.frombuffer(header + bytes([0xFD, 0xFC, 0x10, 1, 0, 2, 0]), dtype=np.uint8)
    assert _record_end(atis, EVENTS_START, True) == len(atis)
    assert _record_end(atis, EVENTS_START, False) != len(atis)  # 0xFD opens an event in a DVS file
