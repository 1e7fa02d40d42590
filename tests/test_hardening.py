"""Issue #12 hardening: no lost or faked work, no tracebacks, no silent garbage."""

from __future__ import annotations

import json
import os
import stat
import struct
import subprocess
import sys

import numpy as np
import pytest

from siamevent.cli import fit_message, join_negative_values, build_parser, main
from siamevent.data.sequence import (
    REPLACED_INFIX,
    Sequence,
    read_boxes,
    read_timestamps_us,
    recover_replaced,
    replace_directory,
)
from siamevent.errors import EventFormatError, EventValidationError, SequenceError, SiamEventError, quote
from siamevent.events.container import EventStream
from siamevent.events.formats.common import EmptyEventFileWarning, TruncatedFileWarning, native_output
from siamevent.events.io import iter_event_chunks, read_events, write_events
from siamevent.io_utils import LockHeldError, check_output_file, exclusive_lock
from siamevent.times import MAX_EVERY_MS_TIMESTAMPS, timestamps_every

from test_simulate_cli import otb_folder  # noqa: F401 - fixture


def small_stream(n=400, width=32, height=24, seed=3):
    rng = np.random.default_rng(seed)
    return EventStream.from_arrays(rng.integers(0, width, n), rng.integers(0, height, n),
                                   np.sort(rng.integers(0, 50_000, n)), rng.integers(0, 2, n), width, height)


def one_error_line(capsys, command: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"siamevent {command}: error: "), err[0]
    assert "Traceback" not in err[0]
    return err[0]


# ------------------------------------------------ damaged NumPy files
def test_damaged_npy_header_is_a_format_error(tmp_path):
    np.save(tmp_path / "e.npy", np.rec.fromarrays([[1, 2], [3, 4], [5, 6], [0, 1]], names="x,y,t,p"))
    data = bytearray((tmp_path / "e.npy").read_bytes())
    data[20:40] = b"{" * 20  # the header dict, broken: numpy's parser raised tokenize.TokenError
    (tmp_path / "bad.npy").write_bytes(bytes(data))
    with pytest.raises(EventFormatError, match="bad.npy: cannot load .npy"):
        read_events(tmp_path / "bad.npy")


def test_damaged_npz_stream_is_a_format_error(tmp_path):
    write_events(small_stream(5_000), tmp_path / "e.npz")
    data = bytearray((tmp_path / "e.npz").read_bytes())
    middle = len(data) // 3
    data[middle:middle + 64] = bytes(64)  # deflate data zeroed: zlib.error escaped before
    (tmp_path / "bad.npz").write_bytes(bytes(data))
    with pytest.raises(EventFormatError, match="bad.npz"):
        read_events(tmp_path / "bad.npz")


# ------------------------------------------------ Prophesee corrupt words
def _corrupt_evt3(shared_data, tmp_path, offset_in_payload):
    from siamevent.events.formats.prophesee import parse_header

    source = shared_data / "events" / "evt3" / "expelliarmus_evt3_sample.raw"
    header = parse_header(source)
    data = bytearray(source.read_bytes())
    position = header.data_offset + offset_in_payload
    data[position:position + 2] = b"\xff\xaf"  # event type 0xa: not an EVT 3.0 type
    path = tmp_path / "corrupt.raw"
    path.write_bytes(bytes(data))
    return path


@pytest.mark.parametrize("offset", [1_000, 300_000])
def test_corrupt_evt_word_is_an_error_in_every_reader(shared_data, tmp_path, capfd, offset):
    from siamevent.events.io import convert_events, describe_events

    path = _corrupt_evt3(shared_data, tmp_path, offset)
    for read in (lambda: read_events(path), lambda: list(iter_event_chunks(path, 20_000)),
                 lambda: describe_events(path), lambda: convert_events(path, tmp_path / "out.h5")):
        with pytest.raises(EventFormatError, match="corrupt EVT3 data"):
            read()
    assert not (tmp_path / "out.h5").exists()
    # expelliarmus's own "ERROR: event type not recognised" went into our message, not the terminal
    assert "not recognised" not in capfd.readouterr().err


def test_cli_info_on_corrupt_raw_fails_with_one_line(shared_data, tmp_path, capsys):
    path = _corrupt_evt3(shared_data, tmp_path, 1_000)
    assert main(["info", str(path)]) == 1
    assert "corrupt EVT3 data" in one_error_line(capsys, "info")


def test_native_output_captures_c_level_writes():
    with native_output() as printed:
        os.write(1, b"from fd 1\n")
        os.write(2, b"from fd 2\n")
    assert "from fd 1" in printed.text and "from fd 2" in printed.text
    assert printed.one_line == "from fd 1 / from fd 2"


# ------------------------------------------------ AEDAT 2.0 timestamp jumps
def _aedat2(times):
    return b"#!AER-DAT2.0\r\n" + b"".join(struct.pack(">II", 0, t) for t in times)


def test_single_corrupt_aedat2_timestamp_is_refused_not_unwrapped(tmp_path):
    # Before: the drop after the corrupt value counted as a 32-bit wrap, and every later
    # event moved 2**32 us (71.6 minutes) into the future.
    (tmp_path / "e.aedat").write_bytes(_aedat2([100, 200, 0xF000_0000, 300, 400]))
    with pytest.raises(EventFormatError, match=r"record 2 \(byte 30\).*corrupt.*head -c 30"):
        read_events(tmp_path / "e.aedat")
    with pytest.raises(EventFormatError, match="record 2"):
        list(iter_event_chunks(tmp_path / "e.aedat", 2))


def test_real_aedat2_wrap_still_unwraps(tmp_path):
    (tmp_path / "w.aedat").write_bytes(_aedat2([2**32 - 20, 2**32 - 5, 3, 10]))
    np.testing.assert_array_equal(read_events(tmp_path / "w.aedat").t, [2**32 - 20, 2**32 - 5, 2**32 + 3, 2**32 + 10])


def test_aedat2_cut_inside_header_warns_instead_of_silently_empty(tmp_path):
    (tmp_path / "h.aedat").write_bytes(b"#!AER-DAT2.0\r\n# Start-Time: 2015-0")
    with pytest.warns(TruncatedFileWarning, match="inside its header"), \
            pytest.warns(EmptyEventFileWarning, match="decoded 0 events"):
        assert len(read_events(tmp_path / "h.aedat")) == 0


def test_camera_file_decoding_to_no_events_warns(tmp_path):
    (tmp_path / "h.aedat").write_bytes(b"#!AER-DAT2.0\r\n# End Of ASCII Header\r\n")
    with pytest.warns(EmptyEventFileWarning, match="decoded 0 events"):
        read_events(tmp_path / "h.aedat")


# ------------------------------------------------ huge, NaN, infinite values
def test_text_times_beyond_int64_are_refused(tmp_path):
    (tmp_path / "e.txt").write_text("0.1 1 2 1\n1e30 1 2 0\n")
    with pytest.raises(EventFormatError, match="line 2: time 1e\\+30 s is beyond the int64"):
        read_events(tmp_path / "e.txt")
    with pytest.raises(EventValidationError, match="beyond the int64 range"):
        EventStream.from_arrays([1], [1], [1e19], [1], 4, 4)


@pytest.mark.parametrize("content,match", [
    ("100\n\n\n200\n150\n", r"ts.txt:5: timestamps must increase"),  # line 5, not value 3
    ("100\n1e30\n", r"ts.txt:2: timestamp 1e\+30 us is beyond the int64"),
    ("100\nnan\n", r"ts.txt:2: non-finite"),
    ("100\n" + "x" * 30_000 + "\n", r"ts.txt:2: non-numeric timestamp 'x{80}'\.\.\. \(30,000 characters\)"),
    ("", "no timestamps"),
])
def test_timestamp_file_errors_name_the_line_and_stay_short(tmp_path, content, match):
    (tmp_path / "ts.txt").write_text(content)
    with pytest.raises(SequenceError, match=match) as info:
        read_timestamps_us(tmp_path / "ts.txt")
    assert len(str(info.value)) < 300


def test_long_bad_text_lines_are_quoted_short(tmp_path):
    (tmp_path / "e.txt").write_text("0.1 1 2 1\n0.2 " + "9" * 30_000 + "z 2 1\n")
    with pytest.raises(EventFormatError) as info:
        read_events(tmp_path / "e.txt")
    assert len(str(info.value)) < 400 and "characters)" in str(info.value)
    assert quote("abc") == "'abc'"


@pytest.mark.parametrize("every_ms", [float("nan"), float("inf"), -1.0, 0.0, 1e-7])
def test_every_ms_rejects_non_finite_and_non_positive(every_ms):
    with pytest.raises(SiamEventError, match="--every-ms"):
        timestamps_every(0, 1_000_000, every_ms)


def test_every_ms_huge_gives_one_box_and_tiny_is_capped():
    np.testing.assert_array_equal(timestamps_every(5, 1_000_000, 1e300), [5])
    with pytest.raises(SiamEventError, match="give a larger --every-ms"):
        timestamps_every(0, MAX_EVERY_MS_TIMESTAMPS * 10, 0.001)


# ------------------------------------------------ CLI: one line, only real flags
def test_negative_init_box_is_taken_as_the_option_value():
    parser = build_parser()
    argv = ["track", "f.h5", "--init", "-10,-10,20,20", "--every-ms", "10", "--out", "b.txt"]
    joined = join_negative_values(parser, argv)
    assert "--init=-10,-10,20,20" in joined
    assert parser.parse_args(joined).init == (-10.0, -10.0, 20.0, 20.0)


def test_hints_name_only_flags_the_command_has():
    options = {"track": {"--out"}, "convert": {"--sort", "--columns"}, "info": {"--sort"}}
    message = "e.h5: field 't' decreases at event 3; pass sort=True (CLI: --sort) to sort"
    assert "(CLI: --sort)" in fit_message(message, "info", options)
    fitted = fit_message(message, "track", options)
    assert "(CLI: --sort)" not in fitted and "siamevent convert IN OUT.h5 --sort" in fitted
    assert "\n" not in fit_message("a\nb", "info", options)


def test_unsorted_file_in_track_does_not_advise_a_missing_flag(tmp_path, capsys):
    (tmp_path / "e.txt").write_text("0.2 1 2 1\n0.1 3 4 0\n")
    assert main(["track", str(tmp_path / "e.txt"), "--init", "1,1,2,2", "--every-ms", "10",
                 "--out", str(tmp_path / "b.txt")]) == 1
    line = one_error_line(capsys, "track")
    assert "(CLI: --sort)" not in line and "siamevent convert" in line


def test_upper_case_extension_reads(shared_data, tmp_path):
    source = shared_data / "events" / "evt3" / "expelliarmus_evt3_sample.raw"
    (tmp_path / "REC.RAW").write_bytes(source.read_bytes())
    assert len(read_events(tmp_path / "REC.RAW")) == len(read_events(source))


def test_broken_pipe_exits_quietly(shared_data):
    source = shared_data / "events" / "evt3" / "expelliarmus_evt3_sample.raw"
    # `info --json` of a file, into a pipe whose reader has already gone
    process = subprocess.Popen([sys.executable, "-m", "siamevent.cli", "info", str(source)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    process.stdout.close()
    _, err = process.communicate(timeout=120)
    assert b"Traceback" not in err and b"BrokenPipe" not in err
    assert process.returncode in (0, 141)


def test_unwritable_output_fails_before_work(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(SiamEventError, match="--out .*not a directory"):
        check_output_file(blocker / "boxes.txt", "--out")
    with pytest.raises(SiamEventError, match="is a directory"):
        check_output_file(tmp_path, "--out")


# ------------------------------------------------ truncated JPEG frames
def test_truncated_jpeg_frame_fails_naming_the_frame(otb_folder, tmp_path, capsys):  # noqa: F811
    frame = otb_folder / "img" / "000003.jpg"
    data = frame.read_bytes()
    frame.write_bytes(data[: len(data) * 9 // 10])
    assert main(["simulate", str(otb_folder), "--out", str(tmp_path / "seq")]) == 1
    line = one_error_line(capsys, "simulate")
    assert "000003.jpg: frame 2 is a truncated or corrupt JPEG" in line
    assert not (tmp_path / "seq").exists()


# ------------------------------------------------ never lose a user's work
def test_overwrite_refuses_a_directory_that_is_not_a_sequence(otb_folder, tmp_path, capsys):  # noqa: F811
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "thesis.tex").write_text("years of work")
    assert main(["simulate", str(otb_folder), "--out", str(precious), "--overwrite"]) == 1
    assert "is not a siamevent sequence" in one_error_line(capsys, "simulate")
    assert (precious / "thesis.tex").read_text() == "years of work"


def test_overwrite_refuses_the_input_itself(otb_folder, capsys):  # noqa: F811
    before = sorted(p.name for p in otb_folder.rglob("*"))
    assert main(["simulate", str(otb_folder), "--out", str(otb_folder), "--overwrite"]) == 1
    assert "would replace the input" in one_error_line(capsys, "simulate")
    assert sorted(p.name for p in otb_folder.rglob("*")) == before


def test_overwrite_replaces_a_sequence_and_cleans_stale_staging(otb_folder, tmp_path, capsys):  # noqa: F811
    out = tmp_path / "seq"
    assert main(["simulate", str(otb_folder), "--out", str(out), "--no-upsample"]) == 0
    stale = tmp_path / ".seq.staging.abc123"
    stale.mkdir()
    (stale / "frames").mkdir()
    assert main(["simulate", str(otb_folder), "--out", str(out), "--no-upsample", "--overwrite"]) == 0
    assert not stale.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([otb_folder.name, "seq"])
    Sequence(out)


def test_replacement_killed_between_renames_is_recovered(tmp_path):
    stream = small_stream()
    old = Sequence.create(tmp_path / "seq", stream, np.zeros((2, 4)) + 1, [0, 10], {"version": "old"})
    # the state a kill between "rename old aside" and "rename new in" leaves
    aside = tmp_path / f".seq{REPLACED_INFIX}killed"
    os.replace(old.path, aside)
    assert recover_replaced(tmp_path / "seq") == [aside]
    assert Sequence(tmp_path / "seq").meta["version"] == "old"
    # and after "rename new in", before "delete old": the new one stays, the old copy goes
    aside.mkdir()
    (aside / "leftover").write_text("x")
    recover_replaced(tmp_path / "seq")
    assert not aside.exists() and Sequence(tmp_path / "seq").meta["version"] == "old"


def test_written_sequences_and_files_get_a_plain_mkdir_and_open_mode(otb_folder, tmp_path):  # noqa: F811
    umask = os.umask(0o022)
    try:
        out = tmp_path / "seq"
        assert main(["simulate", str(otb_folder), "--out", str(out), "--no-upsample"]) == 0
        assert main(["simulate", str(otb_folder), "--out", str(out), "--no-upsample", "--overwrite"]) == 0
    finally:
        os.umask(umask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o755
    assert stat.S_IMODE((out / "meta.json").stat().st_mode) == 0o644


def test_replace_directory_keeps_no_aside(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "old").write_text("1")
    (tmp_path / "new").mkdir()
    (tmp_path / "new" / "fresh").write_text("2")
    replace_directory(tmp_path / "new", tmp_path / "a")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a"]
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["fresh"]


def test_exclusive_lock_refuses_a_second_holder(tmp_path):
    with exclusive_lock(tmp_path / ".lock", "--out X"):
        code = ("import sys; from siamevent.io_utils import exclusive_lock\n"
                f"try:\n    with exclusive_lock({str(tmp_path / '.lock')!r}, '--out X'): print('got it')\n"
                "except Exception as e: print(type(e).__name__)")
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60).stdout
        assert out.strip() == "LockHeldError"
    assert not (tmp_path / ".lock").exists()
    with exclusive_lock(tmp_path / ".lock", "--out X"):
        pass
    assert LockHeldError.__mro__[1] is SiamEventError


# ------------------------------------------------ evaluate: no mixed runs
def _evaluate(dataset, out, *extra):
    return main(["evaluate", "--dataset", str(dataset), "--trackers", "kcf", "--out", str(out),
                 "--workers", "1", *extra])


def test_evaluate_refuses_another_runs_results_and_resumes_its_own(tmp_path, capsys):
    from test_evaluate_cli import make_dataset

    dataset = make_dataset(tmp_path / "data")
    out = tmp_path / "out"
    assert _evaluate(dataset, out) == 0
    first = json.loads((out / "results.json").read_text())
    assert first["settings"]["trackers"] == ["kcf"] and first["resumed_results"] == 0
    capsys.readouterr()
    # a different run into the same --out: refused, nothing touched
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert _evaluate(dataset, out, "--include-first") == 1
    assert "holds the results of another evaluation" in one_error_line(capsys, "evaluate")
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    # the same run again: resumes, reusing every whole result
    assert _evaluate(dataset, out) == 0
    again = json.loads((out / "results.json").read_text())
    assert again["resumed_results"] == 2
    # the same scores (fps only to the 1 us rounding of the stored compute times)
    strip_fps = lambda d: {k: v for k, v in d.items() if k != "fps"}  # noqa: E731
    assert strip_fps(again["trackers"]["kcf"]["overall"]) == strip_fps(first["trackers"]["kcf"]["overall"])
    # --overwrite: the other run replaces this one
    assert _evaluate(dataset, out, "--include-first", "--overwrite") == 0
    assert json.loads((out / "results.json").read_text())["skip_first"] is False


def test_evaluate_resume_reruns_only_missing_or_damaged_results(tmp_path):
    from test_evaluate_cli import make_dataset

    dataset = make_dataset(tmp_path / "data")
    out = tmp_path / "out"
    assert _evaluate(dataset, out) == 0
    (out / "results.json").unlink()  # as if killed before the end
    (out / "kcf" / "beta_time.txt").write_text("0.1\n")  # damaged: too few rows
    assert _evaluate(dataset, out) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["resumed_results"] == 1
    assert len((out / "kcf" / "beta_time.txt").read_text().splitlines()) == 10


def test_evaluate_into_a_locked_out_fails_at_once(tmp_path, capsys):
    from siamevent.evaluation.experiment import LOCK_FILE
    from test_evaluate_cli import make_dataset

    dataset = make_dataset(tmp_path / "data", names=("alpha",))
    out = tmp_path / "out"
    with exclusive_lock(out / LOCK_FILE, "test holder"):
        assert _evaluate(dataset, out) == 1
    assert "another siamevent run" in one_error_line(capsys, "evaluate")
    assert not (out / "results.json").exists()


def test_init_box_wholly_outside_the_sensor_is_refused_and_negative_corner_accepted(tmp_path, capsys):
    write_events(small_stream(), tmp_path / "e.h5")
    common = ["--every-ms", "10", "--out", str(tmp_path / "b.txt"), "--threads", "1"]
    assert main(["track", str(tmp_path / "e.h5"), "--init", "-100,-100,20,20", *common]) == 1
    assert "lies wholly outside the 32x24 sensor" in one_error_line(capsys, "track")
    assert main(["track", str(tmp_path / "e.h5"), "--init", "-4,-4,12,12", *common]) == 0
    assert len(read_boxes(tmp_path / "b.txt")) == 5


@pytest.mark.parametrize("first_row,match", [
    ("500,30,16,16", "the first GT row (the init box) 500,30,16,16 lies wholly outside the"),
    ("20,28,0,0", "the first GT row (the init box) needs a positive width and height, got w=0, h=0"),
])
def test_a_sequence_whose_init_box_misses_the_sensor_is_refused(tmp_path, capsys, first_row, match):
    # a sequence's own GT row, not only --init: before, it tracked from a box off the sensor, success 0
    from test_evaluate_cli import make_dataset

    sequence = make_dataset(tmp_path / "data", names=("alpha",)) / "alpha"
    gt_file = sequence / "groundtruth_rect.txt"
    rows = gt_file.read_text().splitlines()
    gt_file.write_text("\n".join([first_row, *rows[1:]]) + "\n")
    assert main(["track", str(sequence), "--out", str(tmp_path / "b.txt"), "--threads", "1"]) == 1
    line = one_error_line(capsys, "track")
    assert str(gt_file) in line and match in line
    assert not (tmp_path / "b.txt").exists()


@pytest.mark.parametrize("every_ms", ["nan", "inf", "-5"])
def test_render_and_track_refuse_bad_every_ms_in_one_line(tmp_path, capsys, every_ms):
    write_events(small_stream(), tmp_path / "e.h5")
    assert main(["render", str(tmp_path / "e.h5"), "--every-ms", every_ms, "--out", str(tmp_path / "v.mp4")]) != 0
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.strip().splitlines()[-1].startswith("siamevent render: error:")


def test_convert_checks_its_output_before_reading(tmp_path, capsys):
    write_events(small_stream(), tmp_path / "e.h5")
    (tmp_path / "blocker").write_text("")
    assert main(["convert", str(tmp_path / "e.h5"), str(tmp_path / "blocker" / "out.h5")]) == 1
    assert "OUT " in one_error_line(capsys, "convert")


def test_stale_atomic_temporaries_are_removed_and_nothing_else(tmp_path):
    from siamevent.io_utils import atomic_path, remove_stale_temporaries

    with pytest.raises(KeyboardInterrupt), atomic_path(tmp_path / "plot.png") as tmp:
        kept_name = tmp.name  # what a kill -9 at this point would leave behind
        raise KeyboardInterrupt
    (tmp_path / kept_name).write_bytes(b"half a plot")
    user_files = ["notes.txt", ".hidden", ".a.tmp", "results.json.bak"]
    for name in user_files:
        (tmp_path / name).write_text("mine")
    assert [p.name for p in remove_stale_temporaries(tmp_path)] == [kept_name]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(user_files)


# ------------------------------------------------ outputs that are not files
def test_boxes_to_a_fifo_are_written_into_it_not_renamed_over_it(tmp_path, capsys):
    # --out /dev/null or /dev/stdout: before, the finished file was renamed over the device
    # node (as root, /dev/full became a regular file)
    import threading

    write_events(small_stream(), tmp_path / "e.h5")
    fifo = tmp_path / "boxes.fifo"
    os.mkfifo(fifo)
    received = []
    reader = threading.Thread(target=lambda: received.append(fifo.read_text()), daemon=True)
    reader.start()
    rc = main(["track", str(tmp_path / "e.h5"), "--init", "4,4,12,12", "--every-ms", "10",
               "--out", str(fifo), "--threads", "1"])
    assert rc == 0
    assert stat.S_ISFIFO(os.stat(fifo).st_mode), "the FIFO was replaced by a file"
    reader.join(timeout=60)
    assert not reader.is_alive()
    assert [row.split(",")[:2] for row in received[0].splitlines()][0] == ["4.00", "4.00"]
    assert len(received[0].splitlines()) == 5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["boxes.fifo", "e.h5"]


def test_a_full_disk_is_one_line_naming_the_output_and_keeps_the_old_file(tmp_path, capsys, monkeypatch):
    import errno
    import pathlib

    write_events(small_stream(), tmp_path / "e.h5")
    out = tmp_path / "b.txt"
    out.write_text("the user's earlier boxes\n")

    def disk_full(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pathlib.Path, "write_text", disk_full)
    rc = main(["track", str(tmp_path / "e.h5"), "--init", "4,4,12,12", "--every-ms", "10",
               "--out", str(out), "--threads", "1"])
    monkeypatch.undo()
    assert rc == 1
    assert one_error_line(capsys, "track").endswith(
        f"{out}: no space left on device while writing it; what was there is left as it was")
    assert out.read_text() == "the user's earlier boxes\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.txt", "e.h5"]


def test_track_refuses_to_write_over_its_own_input(tmp_path, capsys):
    # before, `track e.h5 --out e.h5` replaced the recording with five lines of boxes
    from test_evaluate_cli import make_dataset

    write_events(small_stream(), tmp_path / "e.h5")
    recording = (tmp_path / "e.h5").read_bytes()
    (tmp_path / "link.h5").symlink_to(tmp_path / "e.h5")
    common = ["--init", "4,4,12,12", "--every-ms", "10", "--threads", "1"]
    for out in ("e.h5", "link.h5"):
        assert main(["track", str(tmp_path / "e.h5"), *common, "--out", str(tmp_path / out)]) == 1
        assert f"is the input {tmp_path / 'e.h5'}, which writing would destroy" in one_error_line(capsys, "track")
    assert (tmp_path / "e.h5").read_bytes() == recording
    sequence = make_dataset(tmp_path / "data", names=("alpha",)) / "alpha"
    gt = (sequence / "groundtruth_rect.txt").read_text()
    assert main(["track", str(sequence), "--out", str(sequence / "groundtruth_rect.txt"), "--threads", "1"]) == 1
    assert "which writing would destroy" in one_error_line(capsys, "track")
    assert (sequence / "groundtruth_rect.txt").read_text() == gt
    for _ in range(2):  # an earlier run's boxes in the sequence folder are an output, not an input
        assert main(["track", str(sequence), "--out", str(sequence / "boxes.txt"), "--threads", "1"]) == 0


@pytest.mark.parametrize("argv", [
    ["track", "{missing}.h5", "--out", "{new}/boxes.txt", "--video", "{new}/video/boxes.mp4", "--init", "1,1,4,4"],
    ["render", "{missing}.h5", "--out", "{new}/events.mp4"],
    ["convert", "{missing}.h5", "{new}/events.npz"],
    ["simulate", "{missing}.mp4", "--out", "{new}/sequence"],
    ["evaluate", "--dataset", "{missing}", "--trackers", "csrt", "--out", "{new}/results"],
])
def test_a_command_that_fails_removes_the_output_folders_it_made_and_only_those(tmp_path, capsys, argv):
    """`track` and `render` on a missing input left the new folders of --out (and --video) behind."""
    made, mine = tmp_path / "new" / "deeper", tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("the user's")
    for new in (made, mine):
        assert main([token.format(missing=tmp_path / "missing", new=new) for token in argv]) == 1
        assert "error:" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]


def test_an_output_folder_that_takes_no_files_is_named_not_the_temporary(tmp_path, capsys, monkeypatch):
    import errno
    import tempfile

    write_events(small_stream(), tmp_path / "e.h5")
    out = tmp_path / "b.txt"

    def no_entry(*args, **kwargs):
        raise FileNotFoundError(errno.ENOENT, "No such file or directory", str(tmp_path / ".b.txt.x1y2z3w4.tmp.txt"))

    monkeypatch.setattr(tempfile, "mkstemp", no_entry)
    rc = main(["track", str(tmp_path / "e.h5"), "--init", "4,4,12,12", "--every-ms", "10",
               "--out", str(out), "--threads", "1"])
    monkeypatch.undo()
    assert rc == 1
    line = one_error_line(capsys, "track")
    assert f"{out}: no such file or directory" in line and ".tmp" not in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e.h5"]
