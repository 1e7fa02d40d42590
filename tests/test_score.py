"""``siamevent score`` on result folders of any layout; evaluate never writes over a result it did not write;
one result has one score; trackers from outside the package run by name."""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest

from siamevent.cli import main
from siamevent.evaluation.metrics import evaluate_boxes
from test_evaluate_cli import make_dataset

REPLAY = "outside_trackers:Replay"
DOCS = Path(__file__).resolve().parents[1] / "docs" / "evaluation.md"


def md5(path: Path) -> str:
    return hashlib.md5(path.read_bytes()).hexdigest()


def evaluate(dataset, out, *extra, trackers=REPLAY) -> int:
    return main(["evaluate", "--dataset", str(dataset), "--trackers", trackers, "--out", str(out),
                 "--workers", "1", *extra])


def test_evaluate_moves_aside_a_result_file_whose_rows_do_not_match_instead_of_overwriting_it(tmp_path, capsys):
    dataset = make_dataset(tmp_path / "data")
    out = tmp_path / "out"
    assert evaluate(dataset, out) == 0
    result_file = out / REPLAY / "alpha.txt"
    result_file.write_text(result_file.read_text() + "1,2,3,4\n")  # 11 rows for 10 GT rows: not this run's
    foreign = md5(result_file)
    with pytest.warns(UserWarning) as warned:
        assert evaluate(dataset, out) == 0
    moved = out / REPLAY / "alpha.txt.moved"
    assert md5(moved) == foreign
    assert len(result_file.read_text().splitlines()) == 10
    lines = [str(w.message) for w in warned if "alpha" in str(w.message)]
    assert len(lines) == 1 and "11 rows" in lines[0] and "kept as alpha.txt.moved, alpha_time.txt.moved" in lines[0]


def test_evaluate_into_a_folder_without_settings_keeps_the_result_files_already_there(tmp_path, capsys):
    dataset = make_dataset(tmp_path / "data", names=("alpha",))
    out = tmp_path / "out"
    (out / REPLAY).mkdir(parents=True)
    (out / REPLAY / "alpha.txt").write_text("1,1,5,5\n" * 10)  # whole, but no run of ours wrote it
    with pytest.warns(UserWarning, match="kept as alpha.txt.moved"):
        assert evaluate(dataset, out) == 0
    assert (out / REPLAY / "alpha.txt.moved").read_text() == "1,1,5,5\n" * 10


def test_a_fresh_run_and_a_resumed_run_give_the_same_scores_from_three_decimal_files(tmp_path):
    dataset = make_dataset(tmp_path / "data")
    out = tmp_path / "out"
    assert evaluate(dataset, out) == 0
    fresh = json.loads((out / "results.json").read_text())
    rows = (out / REPLAY / "alpha.txt").read_text().splitlines()
    assert all(re.fullmatch(r"(-?\d+\.\d{3}|nan)(,(-?\d+\.\d{3}|nan)){3}", row) for row in rows)
    assert evaluate(dataset, out) == 0  # resumes: scores the files read back
    resumed = json.loads((out / "results.json").read_text())
    assert resumed["resumed_results"] == 2
    assert resumed["trackers"] == fresh["trackers"]


def pysot_folder(root: Path, tracker: str, boxes_by_sequence: dict) -> Path:
    """A result folder as pysot's tools/test.py writes one for an OPE dataset (OTB100, UAV123, LaSOT):
    results/<dataset>/<model>/<video>.txt, one ``','.join(str(v))`` line per frame, 1-based boxes, no times."""
    folder = root / "OTB100" / tracker
    folder.mkdir(parents=True)
    for name, boxes in boxes_by_sequence.items():
        (folder / f"{name}.txt").write_text("".join(",".join(str(float(v)) for v in box) + "\n" for box in boxes))
    return root / "OTB100"


def test_score_reads_pysot_and_got10k_layouts_with_no_edits(tmp_path, capsys):
    from siamevent.data.sequence import Dataset

    dataset = make_dataset(tmp_path / "data")
    sequences = {seq.name: seq.groundtruth for seq in Dataset(dataset)}
    rng = np.random.default_rng(3)
    ours = {}
    for name, gt in sequences.items():
        boxes = np.where(np.isfinite(gt), gt, 30.0) + rng.normal(0, 2.0, gt.shape) * [1, 1, 0.3, 0.3]
        boxes[0] = gt[0]
        ours[name] = boxes
    results = pysot_folder(tmp_path / "results", "SiamRPN++", {n: b + [1, 1, 0, 0] for n, b in ours.items()})
    got10k_dir = results / "MyTracker"  # got10k's GOT-10k layout: <seq>/<seq>_001.txt and <seq>_time.txt
    for name, boxes in ours.items():
        (got10k_dir / name).mkdir(parents=True)
        np.savetxt(got10k_dir / name / f"{name}_001.txt", boxes + [1, 1, 0, 0], fmt="%.4f", delimiter=",")
        np.savetxt(got10k_dir / name / f"{name}_time.txt", np.full(len(boxes), 0.01), fmt="%.8f")
    before = {p: md5(p) for p in results.rglob("*") if p.is_file()}
    out = tmp_path / "scores"
    assert main(["score", "--results", str(results), "--dataset", str(dataset), "--out", str(out),
                 "--box-origin", "1"]) == 0
    report = json.loads((out / "results.json").read_text())
    assert set(report["trackers"]) == {"SiamRPN++", "MyTracker"}
    for name, boxes in ours.items():
        expected = evaluate_boxes(boxes, sequences[name]).success_score
        assert report["trackers"]["SiamRPN++"]["sequences"][name]["success_score"] == pytest.approx(expected, abs=1e-9)
        assert report["trackers"]["MyTracker"]["sequences"][name]["success_score"] == pytest.approx(expected, abs=1e-3)
    assert report["trackers"]["MyTracker"]["overall"]["fps"] == pytest.approx(100.0)
    assert np.isnan(report["trackers"]["SiamRPN++"]["overall"]["fps"])  # pysot's OTB results carry no times
    assert "| SiamRPN++ |" in (out / "results.md").read_text()
    assert (out / "success_plot.png").is_file() and (out / "precision_plot.png").is_file()
    assert before == {p: md5(p) for p in results.rglob("*") if p.is_file()}  # nothing written into the results

    # read as 0-based, the same files score lower: the origin matters, and is the user's to say
    assert main(["score", "--results", str(results), "--dataset", str(dataset), "--out", str(out),
                 "--trackers", "SiamRPN++"]) == 0
    shifted = json.loads((out / "results.json").read_text())["trackers"]["SiamRPN++"]["overall"]["success_score"]
    assert shifted < report["trackers"]["SiamRPN++"]["overall"]["success_score"]


def test_score_reports_a_tracker_with_a_mismatched_file_and_scores_the_others(tmp_path, capsys):
    dataset = make_dataset(tmp_path / "data")
    evaluated = tmp_path / "evaluated"
    assert evaluate(dataset, evaluated) == 0
    short = evaluated / "short"
    short.mkdir()
    for name in ("alpha", "beta"):
        lines = (evaluated / REPLAY / f"{name}.txt").read_text().splitlines()
        (short / f"{name}.txt").write_text("\n".join(lines[:-1]) + "\n")
    capsys.readouterr()
    out = tmp_path / "scores"
    assert main(["score", "--results", str(evaluated), "--dataset", str(dataset), "--out", str(out)]) == 0
    err = capsys.readouterr().err.splitlines()
    assert [line for line in err if "short" in line] == [
        line for line in err if "not scored" in line] and len(err) == 1 and "9 rows where the GT has 10" in err[0]
    report = json.loads((out / "results.json").read_text())
    evaluated_report = json.loads((evaluated / "results.json").read_text())
    assert set(report["trackers"]) == {REPLAY} and "short" in report["failures"]
    assert report["trackers"][REPLAY]["overall"] == evaluated_report["trackers"][REPLAY]["overall"]
    # score writes into no result folder, nor over a results.json that evaluate wrote
    assert main(["score", "--results", str(evaluated), "--dataset", str(dataset), "--out", str(evaluated)]) == 1
    assert "is the --results folder" in capsys.readouterr().err
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere" / "results.json").write_bytes((evaluated / "results.json").read_bytes())
    assert main(["score", "--results", str(evaluated), "--dataset", str(dataset),
                 "--out", str(tmp_path / "elsewhere")]) == 1
    assert "did not write" in capsys.readouterr().err


@pytest.mark.parametrize("spec, message", [
    ("no_such_module_xyz:Tracker", "cannot import module 'no_such_module_xyz'"),
    ("outside_trackers:Missing", "has no 'Missing'"),
    ("outside_trackers:NotATracker", "is not a Tracker"),
    ("plainly-unknown", "unknown tracker"),
    ("broken_plugin:Tracker", "importing module 'broken_plugin' failed: RuntimeError: needs a licence key"),
])
def test_an_outside_tracker_that_cannot_be_used_fails_in_one_line(tmp_path, capsys, monkeypatch, spec, message):
    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "broken_plugin.py").write_text("raise RuntimeError('needs a licence key')\n")
    monkeypatch.syspath_prepend(str(tmp_path / "plugins"))
    dataset = make_dataset(tmp_path / "data", names=("alpha",))
    assert evaluate(dataset, tmp_path / "out", trackers=spec) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and message in err and "Traceback" not in err


def test_an_entry_point_tracker_runs_by_its_name(tmp_path, monkeypatch):
    """An installed package registers a tracker in the siamevent.trackers group."""
    dist = tmp_path / "site" / "my_trackers-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: my-trackers\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[siamevent.trackers]\nreplay = outside_trackers:Replay\n")
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    dataset = make_dataset(tmp_path / "data", names=("alpha",))
    out = tmp_path / "out"
    assert evaluate(dataset, out, trackers="replay") == 0
    assert "replay" in json.loads((out / "results.json").read_text())["trackers"]


def docs_example() -> str:
    text = DOCS.read_text()
    block = next(b for b in re.findall(r"```python\n(.*?)```", text, re.S) if "class OpenCVMIL" in b)
    return block


def test_the_docs_example_wraps_an_opencv_tracker_that_evaluate_runs_by_module_and_class(tmp_path, monkeypatch):
    module = tmp_path / "plugins" / "mytrackers.py"
    module.parent.mkdir()
    module.write_text(docs_example())
    monkeypatch.syspath_prepend(str(module.parent))
    dataset = make_dataset(tmp_path / "data")
    out = tmp_path / "out"
    assert main(["evaluate", "--dataset", str(dataset), "--trackers", "mytrackers:OpenCVMIL", "--out", str(out),
                 "--workers", "2"]) == 0  # the spawned workers import it too
    overall = json.loads((out / "results.json").read_text())["trackers"]["mytrackers:OpenCVMIL"]["overall"]
    assert overall["num_frames"] == 16 and overall["success_score"] > 0.2  # it follows the square, if loosely
    boxes = (out / "mytrackers:OpenCVMIL" / "alpha.txt").read_text().splitlines()
    assert len(boxes) == 10 and len(set(boxes[1:])) > 1  # OpenCV's boxes, not the init box repeated


@pytest.mark.parametrize("format, split, box_origin", [("otb", None, 1), ("vot", None, 1), ("got10k", "val", 0)])
def test_score_takes_a_raw_otb_vot_or_got10k_folder_as_the_gt(tmp_path, format, split, box_origin):
    """Results as got10k or pysot write them, in the frame of the GT files they read (OTB's and VOT's
    1-based, GOT-10k's as given), scored against the benchmark folder itself."""
    import test_benchmark_formats as layouts
    from siamevent.data.benchmarks import open_benchmark

    root = {"otb": layouts.make_otb, "vot": layouts.make_vot, "got10k": layouts.make_got10k}[format](tmp_path / "gt")
    (sequence,) = open_benchmark(root, format, split=split)
    boxes = layouts.gt_rows() + np.random.default_rng(5).normal(0, 3, (layouts.NUM_ROWS, 4)) * [1, 1, 0.5, 0.5]
    results = tmp_path / "results" / "OtherTracker"
    results.mkdir(parents=True)
    np.savetxt(results / f"{sequence.name}.txt", boxes + [box_origin, box_origin, 0, 0], fmt="%.3f", delimiter=",")
    out = tmp_path / "scores"
    argv = ["score", "--results", str(tmp_path / "results"), "--dataset", str(root), "--out", str(out),
            "--box-origin", str(box_origin)] + (["--split", split] if split else [])
    assert main(argv) == 0
    scored = json.loads((out / "results.json").read_text())["trackers"]["OtherTracker"]["overall"]
    expected = evaluate_boxes(np.round(boxes, 3), sequence.groundtruth)
    for key in ("success_score", "precision_score", "precision_20", "normalized_precision"):
        assert scored[key] == pytest.approx(getattr(expected, key), abs=1e-9)


def test_export_refuses_sre_which_has_no_run_from_the_gt_box(tmp_path, capsys):
    dataset = make_dataset(tmp_path / "data", names=("alpha",))
    assert evaluate(dataset, tmp_path / "out", "--protocol", "sre", "--export", "got10k") == 1
    assert "use --protocol ope or tre" in capsys.readouterr().err
