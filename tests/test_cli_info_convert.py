"""``siamevent info`` and ``siamevent convert``: output contract, lossless conversion, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from siamevent.cli import main
from siamevent.events.container import EventStream
from siamevent.events.io import write_events

REQUIRED_KEYS = {"num_events", "width", "height", "t_first_us", "t_last_us", "num_positive", "sum_x", "sum_y",
                 "sum_t_minus_first", "duration_us", "event_rate_hz"}
COMPARED = ("num_events", "width", "height", "t_first_us", "t_last_us", "num_positive", "sum_x", "sum_y",
            "sum_t_minus_first")


def info_json(capsys, *argv) -> dict:
    assert main(["info", *map(str, argv), "--json"]) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def small_stream():
    return EventStream.from_arrays([1, 5, 9], [2, 3, 4], [10, 2_000_010, 4_000_010], [1, 0, 1], 16, 8)


def test_info_json_last_line_has_the_contract_keys(tmp_path, capsys):
    write_events(small_stream(), tmp_path / "e.h5")
    info = info_json(capsys, tmp_path / "e.h5")
    assert REQUIRED_KEYS <= info.keys()
    assert (info["num_events"], info["width"], info["height"], info["num_positive"]) == (3, 16, 8, 2)
    assert (info["t_first_us"], info["t_last_us"], info["duration_us"]) == (10, 4_000_010, 4_000_000)
    assert (info["sum_x"], info["sum_y"], info["sum_t_minus_first"]) == (15, 9, 6_000_000)
    assert info["event_rate_hz"] == pytest.approx(0.75)


def test_info_human_output(tmp_path, capsys):
    write_events(small_stream(), tmp_path / "e.npz")
    assert main(["info", str(tmp_path / "e.npz")]) == 0
    out = capsys.readouterr().out
    for expected in ("events:      3", "sensor:      16 x 8", "first t:     10 us", "last t:      4000010 us",
                     "duration:    4.000000 s", "positives:   2 (66.7%)", "event rate:  0.75 ev/s"):
        assert expected in out


def test_info_on_a_sequence_directory(tmp_path, capsys):
    write_events(small_stream(), tmp_path / "seq" / "events.h5")
    (tmp_path / "seq" / "meta.json").write_text('{"width": 16, "height": 8}')
    assert info_json(capsys, tmp_path / "seq")["num_events"] == 3


def test_info_text_options(tmp_path, capsys):
    (tmp_path / "e.csv").write_text("3,4,1,20\n5,6,0,10\n")
    assert main(["info", str(tmp_path / "e.csv"), "--json", "--columns", "x,y,p,t", "--t-unit", "ms", "--sort",
                 "--width", "100", "--height", "50"]) == 0
    captured = capsys.readouterr()
    info = json.loads(captured.out.splitlines()[-1])
    assert captured.err.strip().splitlines() == [
        f"siamevent info: warning: {tmp_path / 'e.csv'}: timestamps were not sorted; sorted them (stable)"
    ]
    assert (info["t_first_us"], info["t_last_us"], info["width"], info["height"]) == (10_000, 20_000, 100, 50)


@pytest.mark.parametrize("suffix", [".h5", ".npz", ".txt"])
def test_convert_keeps_every_event_of_every_reference_file(shared_data, tmp_path, capsys, suffix):
    reference = json.loads((shared_data / "events" / "reference.json").read_text())
    for relative in reference:
        source = shared_data / "events" / relative
        if suffix == ".txt" and source.stat().st_size > 1_200_000:
            continue  # text output of the multi-MB recordings is slow to write and adds nothing new
        target = tmp_path / (source.stem + suffix)
        assert main(["convert", str(source), str(target)]) == 0
        assert "wrote" in capsys.readouterr().out
        before, after = info_json(capsys, source), info_json(capsys, target)
        assert {k: after[k] for k in COMPARED} == {k: before[k] for k in COMPARED}, relative


def test_convert_sorts_on_request(tmp_path, capsys):
    (tmp_path / "e.txt").write_text("0.2 1 2 1\n0.1 3 4 0\n")
    assert main(["convert", str(tmp_path / "e.txt"), str(tmp_path / "e.h5")]) == 1
    assert "--sort" in capsys.readouterr().err
    assert not (tmp_path / "e.h5").exists()
    assert main(["convert", str(tmp_path / "e.txt"), str(tmp_path / "e.h5"), "--sort"]) == 0
    assert "warning: " in capsys.readouterr().err
    np.testing.assert_array_equal(
        [info_json(capsys, tmp_path / "e.h5")[k] for k in ("t_first_us", "t_last_us")], [100_000, 200_000]
    )


@pytest.mark.parametrize(
    "argv_tail,message",
    [
        (["missing.h5"], "no such file"),
        (["bad.xyz"], "unknown event file extension"),
        (["empty.raw"], "file is empty"),
        (["wrong.aedat4"], "not in AEDAT 4 format"),
        (["nan.txt"], "non-finite value"),
    ],
)
def test_bad_input_gives_one_line_and_exit_1(tmp_path, capsys, argv_tail, message):
    (tmp_path / "bad.xyz").write_text("x")
    (tmp_path / "empty.raw").write_bytes(b"")
    (tmp_path / "wrong.aedat4").write_bytes(b"#!AER-DAT2.0\r\n" + b"\0" * 16)
    (tmp_path / "nan.txt").write_text("0.1 1 2 1\nnan 1 2 0\n")
    assert main(["info", *(str(tmp_path / a) for a in argv_tail)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and str(tmp_path) in err[0]


def test_convert_to_unwritable_extension_fails_cleanly(tmp_path, capsys):
    write_events(small_stream(), tmp_path / "e.h5")
    assert main(["convert", str(tmp_path / "e.h5"), str(tmp_path / "out.es")]) == 1
    assert "cannot write extension '.es'" in capsys.readouterr().err


def test_entry_point_prints_no_traceback(tmp_path):
    (tmp_path / "cut.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 40)
    result = subprocess.run(
        [sys.executable, "-m", "siamevent.cli", "info", str(tmp_path / "cut.h5"), "--json"],
        capture_output=True, text=True, timeout=120,
    )
    assert result.returncode == 1
    assert "Traceback" not in result.stderr and result.stderr.startswith("siamevent info: error:")
