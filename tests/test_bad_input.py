"""Malformed input raises one clear siamevent error naming the file (never a library traceback)."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from siamevent.cli import main
from siamevent.errors import EventFormatError, EventValidationError, SiamEventError
from siamevent.events.container import EventStream
from siamevent.events.formats.common import TruncatedFileWarning
from siamevent.events.io import FORMATS, iter_event_chunks, read_events, write_events

BINARY_MAGIC_CHECKED = [".aedat4", ".aedat", ".raw", ".es", ".h5", ".hdf5", ".npz", ".npy", ".dat"]


def small_stream(n=300):
    rng = np.random.default_rng(1)
    return EventStream.from_arrays(
        rng.integers(0, 32, n), rng.integers(0, 24, n), np.sort(rng.integers(0, 10_000, n)), rng.integers(0, 2, n), 32, 24
    )


def raises_naming(path, error=SiamEventError, match=None, **kw):
    with pytest.raises(error, match=match) as info:
        read_events(path, **kw)
    assert str(path) in str(info.value)
    return info.value


# ----------------------------------------------------- paths and extensions
def test_missing_path(tmp_path):
    raises_naming(tmp_path / "absent.h5", EventFormatError, "no such file")


def test_unknown_extension(tmp_path):
    (tmp_path / "events.xyz").write_bytes(b"1 2 3 4\n")
    raises_naming(tmp_path / "events.xyz", EventFormatError, "unknown event file extension '.xyz'")


def test_directory_without_events_h5(tmp_path):
    raises_naming(tmp_path, EventFormatError, "without events.h5")


@pytest.mark.parametrize("suffix", sorted(FORMATS))
def test_empty_file(tmp_path, suffix):
    (tmp_path / f"empty{suffix}").write_bytes(b"")
    raises_naming(tmp_path / f"empty{suffix}", EventFormatError, "file is empty")


@pytest.mark.parametrize("suffix", BINARY_MAGIC_CHECKED)
def test_wrong_magic_bytes(tmp_path, suffix):
    path = tmp_path / f"wrong{suffix}"
    path.write_bytes(b"this is plainly not an event file\n" * 4)
    raises_naming(path, EventFormatError)


def test_text_options_rejected_for_binary_formats(tmp_path):
    write_events(small_stream(), tmp_path / "e.h5")
    raises_naming(tmp_path / "e.h5", EventFormatError, "text files only", columns="x,y,t,p")


def test_other_aedat_versions_are_named(tmp_path):
    (tmp_path / "v3.aedat").write_bytes(b"#!AER-DAT3.1\r\n#!END-HEADER\r\n" + b"\0" * 28)
    raises_naming(tmp_path / "v3.aedat", EventFormatError, "other AEDAT version")
    (tmp_path / "davis.aedat").write_bytes(b"#!AER-DAT2.0\r\n# AEChip: eu.seebetter.ini.chips.davis.DAVIS240C\r\n" + b"\0" * 8)
    raises_naming(tmp_path / "davis.aedat", EventFormatError, "not a DVS128")


# ---------------------------------------------------------------- truncation
def test_truncated_hdf5(tmp_path):
    write_events(small_stream(5_000), tmp_path / "full.h5")
    data = (tmp_path / "full.h5").read_bytes()
    (tmp_path / "cut.h5").write_bytes(data[: len(data) // 2])
    raises_naming(tmp_path / "cut.h5", EventFormatError, "h5py")


def test_truncated_npz(tmp_path):
    write_events(small_stream(), tmp_path / "full.npz")
    data = (tmp_path / "full.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    raises_naming(tmp_path / "cut.npz", EventFormatError)


def test_text_cut_mid_line_keeps_complete_lines(tmp_path):
    (tmp_path / "cut.txt").write_text("0.000001 1 2 1\n0.000002 3 4 0\n0.0000")
    with pytest.warns(TruncatedFileWarning, match="last line 3"):
        stream = read_events(tmp_path / "cut.txt")
    np.testing.assert_array_equal(stream.t, [1, 2])


@pytest.mark.parametrize(
    "relative,cut",
    [("evt3/expelliarmus_evt3_sample.raw", 300_001), ("evt2/faery_evt2.raw", 500_001),
     ("aedat4/tonic_sample.aedat4", 500_003), ("dat/tonic_sample_ncars.dat", 10_003)],
)
def test_real_files_cut_mid_record_decode_a_prefix(shared_data, tmp_path, relative, cut):
    source = shared_data / "events" / relative
    full = read_events(source)
    path = tmp_path / source.name
    path.write_bytes(source.read_bytes()[:cut])
    with pytest.warns(TruncatedFileWarning, match=source.name):
        prefix = read_events(path)
    assert 0 < len(prefix) < len(full)
    np.testing.assert_array_equal(prefix.events, full.events[: len(prefix)])


def test_corrupt_evt_payload(tmp_path):
    rng = np.random.default_rng(0)
    (tmp_path / "noise.raw").write_bytes(b"% evt 3.0\n% end\n" + rng.bytes(4_000))
    raises_naming(tmp_path / "noise.raw", EventFormatError, "expelliarmus")


@pytest.mark.parametrize("name,magic", [("zeros.aedat4", b"#!AER-DAT4.0\r\n"), ("zeros.es", b"Event Stream")])
def test_rust_decoder_panic_is_one_line(tmp_path, capfd, name, magic):
    # aedat and faery are Rust: on this input aedat panics (pyo3's PanicException is a
    # BaseException, which `except Exception` misses) and prints a backtrace to fd 2
    path = tmp_path / name
    path.write_bytes(magic + b"\x00" * 50)
    assert main(["info", str(path)]) == 1
    err = capfd.readouterr().err.strip()
    assert err.startswith(f"siamevent info: error: {path}: ") and "could not decode" in err
    assert "\n" not in err and "panicked" not in err and "Traceback" not in err


def test_raw_without_encoding_header(tmp_path):
    (tmp_path / "bare.raw").write_bytes(b"% date today\n" + b"\x00" * 64)
    raises_naming(tmp_path / "bare.raw", EventFormatError, "EVT encoding is unknown")


# ------------------------------------------------------------- bad values
@pytest.mark.parametrize(
    "content,match",
    [
        ("0.1 1 2 1\n0.2 nan 2 0\n", "line 2: non-finite value nan in column 'x'"),
        ("0.1 1 2 1\n0.2 one 2 0\n", "line 2: non-numeric value 'one'"),
        ("0.1 1 2 1\n0.2 1 2\n0.3 1 2 1\n", "line 2 has 3 values, expected 4"),
        ("0.1 1 2 1 7\n", "columns spec names 4"),
        ("0.1 1.5 2 1\n", "non-integer"),
        ("0.1 1 2 3\n", "field 'p'"),
    ],
)
def test_malformed_text(tmp_path, content, match):
    (tmp_path / "bad.txt").write_text(content)
    raises_naming(tmp_path / "bad.txt", SiamEventError, match)


def test_binary_garbage_with_text_extension(tmp_path):
    (tmp_path / "bin.txt").write_bytes(b"\xff\xfe\x00\x01" * 10)
    raises_naming(tmp_path / "bin.txt", EventFormatError, "not a text file")


def test_bad_columns_and_time_unit(tmp_path):
    (tmp_path / "e.txt").write_text("0.1 1 2 1\n")
    raises_naming(tmp_path / "e.txt", EventFormatError, "unknown name", columns="x,y,q,t")
    raises_naming(tmp_path / "e.txt", EventFormatError, "'t' must appear exactly once", columns="x,y,p,_")
    raises_naming(tmp_path / "e.txt", EventFormatError, "t_unit", t_unit="hours")


def test_negative_coordinate(tmp_path):
    (tmp_path / "neg.txt").write_text("0.1 -1 2 1\n")
    raises_naming(tmp_path / "neg.txt", EventValidationError, "negative")
    np.savez(tmp_path / "neg.npz", x=np.array([-3]), y=np.array([1]), t=np.array([0]), p=np.array([1]))
    raises_naming(tmp_path / "neg.npz", EventValidationError, "negative")


def test_out_of_sensor_coordinate(tmp_path):
    (tmp_path / "e.txt").write_text("0.1 50 2 1\n")
    raises_naming(tmp_path / "e.txt", EventValidationError, "outside the sensor width 40", width=40, height=30)
    (tmp_path / "aedat.aedat").write_bytes(
        b"#!AER-DAT2.0\r\n" + struct.pack(">II", (100 << 8), 5)
    )
    raises_naming(tmp_path / "aedat.aedat", EventValidationError, "height 64", width=128, height=64)


def test_unsorted_timestamps_raise_unless_sort(tmp_path):
    (tmp_path / "e.txt").write_text("0.2 1 2 1\n0.1 3 4 0\n")
    raises_naming(tmp_path / "e.txt", EventValidationError, "decreases at event 1")
    with pytest.warns(UserWarning, match="sorted"):
        stream = read_events(tmp_path / "e.txt", sort=True)
    np.testing.assert_array_equal(stream.t, [100_000, 200_000])


def test_unsorted_across_chunks(tmp_path):
    (tmp_path / "e.aedat").write_bytes(
        b"#!AER-DAT2.0\r\n" + b"".join(struct.pack(">II", 0, t) for t in (10, 20, 5, 30))
    )
    with pytest.raises(EventValidationError, match="between chunks 0 and 1"):
        list(iter_event_chunks(tmp_path / "e.aedat", 2))


def test_npy_without_event_fields(tmp_path):
    np.save(tmp_path / "plain.npy", np.zeros((4, 4)))
    raises_naming(tmp_path / "plain.npy", EventFormatError, "structured array")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    raises_naming(tmp_path / "other.npz", EventFormatError, "expected arrays x, y, t, p")


def test_hdf5_with_other_layout(tmp_path):
    import h5py

    with h5py.File(tmp_path / "other.h5", "w") as h5:
        h5["frames"] = np.zeros((2, 3))
    raises_naming(tmp_path / "other.h5", EventFormatError, "lacks dataset")
    with h5py.File(tmp_path / "float.h5", "w") as h5:
        for name in "xyp":
            h5[f"events/{name}"] = np.zeros(3, np.uint16)
        h5["events/t"] = np.zeros(3, np.float64)
    raises_naming(tmp_path / "float.h5", EventFormatError, "events/t has dtype float64")


def test_unwritable_extension(tmp_path):
    with pytest.raises(EventFormatError, match="cannot write extension '.aedat4'"):
        write_events(small_stream(), tmp_path / "out.aedat4")
