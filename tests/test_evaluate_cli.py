"""``siamevent evaluate`` end to end on two tiny generated sequences."""

import json

import numpy as np
import pytest

from siamevent.cli import main
from test_baselines import HEIGHT, WIDTH, moving_square_events

pytest.importorskip("siamevent.events.io")


def make_dataset(root, names=("alpha", "beta")):
    import cv2

    from siamevent.data.sequence import Sequence

    ts = np.arange(1, 11) * 10_000
    gt = np.array([[20 + k, 28, 16, 16] for k in range(1, 11)], float)
    gt[4] = np.nan  # out of view: skipped by the metrics

    def write_frames(folder):
        (folder / "frames").mkdir()
        for k in range(len(ts)):
            image = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
            image[28:44, 21 + k:37 + k] = 255
            cv2.imwrite(str(folder / "frames" / f"{k:06d}.png"), image)

    for seed, name in enumerate(names):
        Sequence.create(root / name, moving_square_events(seed=seed, steps=10), gt, ts,
                        {"source": "test"}, extra_writer=write_frames)
    return root


def test_evaluate_writes_results_and_reports_missing_weights(tmp_path, capsys):
    dataset = make_dataset(tmp_path / "data")
    out = tmp_path / "out"
    rc = main(["evaluate", "--dataset", str(dataset), "--trackers", "kcf,csrt-frames,siamfc",
               "--out", str(out), "--workers", "2", "--streaming",
               "--siamfc-weights", str(tmp_path / "missing.pt")])
    captured = capsys.readouterr()
    assert rc == 0
    failure_lines = [line for line in captured.err.splitlines() if "siamfc failed" in line]
    assert len(failure_lines) == 1 and "missing.pt" in failure_lines[0]
    assert "Traceback" not in captured.err
    for tracker in ("kcf", "csrt-frames"):
        for seq in ("alpha", "beta"):
            rows = (out / tracker / f"{seq}.txt").read_text().splitlines()
            assert len(rows) == 10 and len(rows[0].split(",")) == 4
            assert len((out / tracker / f"{seq}_time.txt").read_text().splitlines()) == 10
            assert (out / "streaming" / tracker / f"{seq}.txt").is_file()
    results = json.loads((out / "results.json").read_text())
    assert set(results["trackers"]) == {"kcf", "csrt-frames"} and "siamfc" in results["failures"]
    overall = results["trackers"]["csrt-frames"]["overall"]
    for key in ("success_score", "precision_score", "success_rate", "precision_20", "normalized_precision", "fps"):
        assert key in overall
    assert overall["success_rate"] > 0.5  # a bright square on black is easy for CSRT
    assert overall["num_frames"] == 2 * 8  # 10 rows - init - one NaN row, two sequences
    assert "streaming" in results["trackers"]["kcf"]
    markdown = (out / "results.md").read_text()
    assert "| csrt-frames |" in markdown and "alpha" in markdown and "Offline vs streaming" in markdown
    for plot in ("success_plot.png", "precision_plot.png"):
        assert (out / plot).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_evaluate_rejects_unknown_tracker_and_sequence(tmp_path, capsys):
    dataset = make_dataset(tmp_path / "data", names=("alpha",))
    assert main(["evaluate", "--dataset", str(dataset), "--trackers", "nope", "--out", str(tmp_path / "o")]) == 1
    assert "unknown tracker" in capsys.readouterr().err
    assert main(["evaluate", "--dataset", str(dataset), "--trackers", "kcf", "--sequences", "zeta",
                 "--out", str(tmp_path / "o"), "--workers", "1"]) == 1
    assert "zeta" in capsys.readouterr().err
    assert main(["evaluate", "--dataset", str(dataset), "--trackers", "siamevent", "--tracker-set",
                 "max_search_denisty=0.1", "--out", str(tmp_path / "o")]) == 1
    assert "unknown key" in capsys.readouterr().err


def test_sequences_without_init_box_are_skipped_with_a_warning(tmp_path):
    from siamevent.data.sequence import Sequence

    dataset = make_dataset(tmp_path / "data", names=("alpha",))
    Sequence.create(dataset / "no_gt", moving_square_events(seed=5, steps=10), np.full((10, 4), np.nan),
                    np.arange(1, 11) * 10_000, {"source": "video without GT"})
    out = tmp_path / "out"
    with pytest.warns(UserWarning, match=r"skipping \['no_gt'\]"):
        rc = main(["evaluate", "--dataset", str(dataset), "--trackers", "kcf", "--out", str(out), "--workers", "1"])
    assert rc == 0
    results = json.loads((out / "results.json").read_text())
    assert results["skipped_sequences"] == ["no_gt"] and results["sequences"] == ["alpha"]
    assert "kcf" in results["trackers"]


def test_tre_runs_from_each_segment_start_and_pools_their_rows(tmp_path, capsys):
    from siamevent.data.sequence import read_boxes

    dataset = make_dataset(tmp_path / "data")
    out, ope = tmp_path / "tre", tmp_path / "ope"
    args = ["evaluate", "--dataset", str(dataset), "--trackers", "kcf,csrt-frames", "--workers", "1"]
    assert main([*args, "--out", str(ope)]) == 0
    assert main([*args, "--out", str(out), "--protocol", "tre", "--segments", "5"]) == 0
    assert "TRE, 5 segments" in capsys.readouterr().out
    results = json.loads((out / "results.json").read_text())
    # rows 0, 2, 4, 6, 8 begin the segments; row 4 has no GT box, so its segment starts at row 5
    assert results["protocol"] == {"name": "tre", "segments": 5, "starts": {"alpha": [0, 2, 5, 6, 8],
                                                                             "beta": [0, 2, 5, 6, 8]}}
    gt = np.loadtxt(dataset / "alpha" / "groundtruth_rect.txt", delimiter=",")
    for tracker in ("kcf", "csrt-frames"):
        for start in (2, 5, 6, 8):
            boxes = read_boxes(out / tracker / f"alpha_start{start}.txt")
            assert len(boxes) == 10 - start and np.allclose(boxes[0], gt[start])
            assert len((out / tracker / f"alpha_start{start}_time.txt").read_text().splitlines()) == 10 - start
    one_pass = json.loads((ope / "results.json").read_text())
    assert "protocol" not in one_pass["settings"] and one_pass["protocol"] == {"name": "ope"}
    for tracker in ("kcf", "csrt-frames"):
        # the run from row 0 is OPE's, and is reported beside the TRE scores
        assert results["trackers"][tracker]["ope"]["overall"]["success_score"] == pytest.approx(
            one_pass["trackers"][tracker]["overall"]["success_score"])
        # pooled rows: per sequence 8 + 6 + 4 + 3 + 1 (each run less its init row, less the NaN row 4)
        assert results["trackers"][tracker]["overall"]["num_frames"] == 2 * 22
    assert "Protocol: TRE, 5 segments" in (out / "results.md").read_text()

    assert main([*args, "--out", str(out), "--protocol", "tre", "--segments", "5"]) == 0
    assert "20 result(s) of the interrupted run reused" in capsys.readouterr().err
    assert main([*args, "--out", str(out)]) == 1
    assert "differs in protocol" in capsys.readouterr().err
    assert main([*args, "--out", str(tmp_path / "s"), "--protocol", "tre", "--streaming"]) == 1
    assert "OPE" in capsys.readouterr().err
    assert main([*args, "--out", str(tmp_path / "s"), "--protocol", "tre", "--segments", "0"]) == 1
    assert "--segments must be at least 1" in capsys.readouterr().err
    assert main([*args, "--out", str(tmp_path / "s"), "--segments", "4"]) == 1
    assert "--protocol ope has none" in capsys.readouterr().err


def test_sre_runs_from_twelve_perturbed_init_boxes(tmp_path, capsys):
    from siamevent.data.sequence import read_boxes
    from siamevent.evaluation.protocol import SRE_SHIFTS, shifted_box

    dataset = make_dataset(tmp_path / "data", names=("alpha",))
    out = tmp_path / "sre"
    assert main(["evaluate", "--dataset", str(dataset), "--trackers", "csrt-frames", "--workers", "1",
                 "--out", str(out), "--protocol", "sre"]) == 0
    assert "SRE, twelve" in capsys.readouterr().out
    results = json.loads((out / "results.json").read_text())
    assert results["protocol"] == {"name": "sre", "shifts": [name for name, _, _ in SRE_SHIFTS]}
    gt = np.loadtxt(dataset / "alpha" / "groundtruth_rect.txt", delimiter=",")
    for name, _, _ in SRE_SHIFTS:
        boxes = read_boxes(out / "csrt-frames" / f"alpha_sre_{name}.txt")
        assert len(boxes) == 10 and np.allclose(boxes[0], shifted_box(gt[0], name, (WIDTH, HEIGHT)), atol=1e-2)
    assert results["trackers"]["csrt-frames"]["overall"]["num_frames"] == 12 * 8
    assert "ope" not in results["trackers"]["csrt-frames"]
    assert not (out / "csrt-frames" / "alpha.txt").exists()


def test_a_frame_tracker_starts_at_a_later_row_only_from_a_suffix_of_the_gt_times(tmp_path):
    from siamevent.data.sequence import Sequence
    from siamevent.errors import TrackingError
    from siamevent.evaluation.registry import make_tracker

    sequence = Sequence(make_dataset(tmp_path / "data", names=("alpha",)) / "alpha")
    tracker = make_tracker("csrt-frames")
    result = tracker.track_sequence(sequence, init_box=sequence.groundtruth[6], timestamps_us=sequence.timestamps_us[6:])
    assert np.array_equal(result.timestamps_us, sequence.timestamps_us[6:]) and len(result.boxes) == 4
    with pytest.raises(TrackingError, match="from one row to its last"):
        tracker.track_sequence(sequence, timestamps_us=sequence.timestamps_us[2:6])
