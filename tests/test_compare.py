"""``siamevent compare``: the paired comparison of two evaluations over their shared sequences."""

from __future__ import annotations

import json

import numpy as np
import pytest

from siamevent.cli import main
from siamevent.errors import SiamEventError
from siamevent.evaluation.paired import paired_comparison


def write_results(path, scores: dict, tracker: str = "siamevent", **more_trackers):
    trackers = {name: {"sequences": {n: {"success_score": s} for n, s in table.items()}}
                for name, table in {tracker: scores, **more_trackers}.items()}
    path.write_text(json.dumps({"trackers": trackers}))
    return path


def test_the_paired_difference_its_interval_and_wins():
    a = {"s1": 0.6, "s2": 0.5, "s3": 0.7, "s4": 0.2}
    b = {"s1": 0.5, "s2": 0.4, "s3": 0.6, "s4": 0.3, "only_b": 0.9}
    comparison = paired_comparison(a, b, resamples=2000, seed=1)
    assert comparison.names == ("s1", "s2", "s3", "s4")
    assert comparison.mean_difference == pytest.approx(0.05)
    assert comparison.standard_error == pytest.approx(np.std([0.1, 0.1, 0.1, -0.1], ddof=1) / 2)
    low, high = comparison.interval
    assert -0.1 <= low < 0.05 < high <= 0.1 and not comparison.resolved
    assert (comparison.wins, comparison.losses) == (3, 1)
    assert paired_comparison(a, b, resamples=2000, seed=1).interval == comparison.interval  # seeded
    clear = paired_comparison({k: v + 0.2 for k, v in b.items()}, b)
    assert clear.resolved and clear.interval[0] == pytest.approx(0.2)
    with pytest.raises(SiamEventError, match="share 1 sequence"):
        paired_comparison({"s1": 0.1}, b)


def test_compare_prints_per_sequence_differences_and_the_summary(tmp_path, capsys):
    a = write_results(tmp_path / "a.json", {"s1": 0.6, "s2": 0.5, "s3": 0.7})
    out_b = tmp_path / "b"
    out_b.mkdir()
    write_results(out_b / "results.json", {"s1": 0.4, "s2": 0.4, "s3": 0.4}, tracker="csrt-frames")
    assert main(["compare", str(a), str(out_b), "--tracker-b", "csrt-frames"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].split() == ["s1", "0.600", "0.400", "+0.200"]
    assert "A - B = +0.200" in lines[-1] and "A higher on 3, lower on 0 of 3" in lines[-1]
    assert main(["compare", str(a), str(out_b), "--tracker-b", "csrt-frames", "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["mean_difference"] == pytest.approx(0.2) and payload["wins"] == 3


def test_compare_fails_in_one_line_on_a_missing_tracker_or_file(tmp_path, capsys):
    a = write_results(tmp_path / "a.json", {"s1": 0.6, "s2": 0.5})
    assert main(["compare", str(a), str(a), "--tracker-b", "kcf"]) != 0
    assert main(["compare", str(a), str(tmp_path / "missing.json")]) != 0
    assert main(["compare", str(a), str(a), "--ope"]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and "kcf" in err[0] and "missing.json" in err[1] and "--ope" in err[2]
    assert "Traceback" not in "".join(err)
