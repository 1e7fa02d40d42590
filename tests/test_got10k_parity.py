"""Our metrics and export against got10k-toolkit's own code (the ``got10k`` package, a test dependency)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from siamevent.cli import main
from siamevent.evaluation.metrics import apply_first_row, mean_curves, sequence_curves

got10k_metrics = pytest.importorskip("got10k.utils.metrics", reason="got10k is a test dependency: pip install got10k")

#: sequence names of got10k's OTB 2015 list, so its OTB dataset class reads the fixture
OTB_NAMES = ("Basketball", "Bolt")


def random_run(rng, rows=200):
    gt = np.column_stack([rng.uniform(0, 200, rows), rng.uniform(0, 150, rows),
                          rng.uniform(5, 60, rows), rng.uniform(5, 60, rows)])
    pred = gt + rng.normal(0, 6, gt.shape) * [1, 1, 0.4, 0.4]
    pred[rng.random(rows) < 0.1] += [40, 0, 0, 0]
    pred[5] = np.nan  # a lost target: a failure for both
    pred[:, 2:] = np.abs(pred[:, 2:])
    return pred, gt


def got10k_experiment():
    from got10k.experiments import ExperimentOTB

    experiment = ExperimentOTB.__new__(ExperimentOTB)  # without its dataset download
    experiment.nbins_iou, experiment.nbins_ce = 21, 51
    return experiment


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_same_boxes_give_got10ks_curves_to_1e_9(seed):
    rng = np.random.default_rng(seed)
    experiment = got10k_experiment()
    ours, theirs = [], []
    for _ in range(3):
        pred, gt = random_run(rng)
        # got10k's OTB rule (the first row replaced by the GT) is ours one word away: first_row="gt"
        boxes = pred.copy()
        boxes[0] = gt[0]
        success, precision = experiment._calc_curves(*experiment._calc_metrics(boxes, gt))
        scored = sequence_curves(apply_first_row(pred, gt, "gt"), gt, skip_first=False)
        np.testing.assert_allclose(scored.success, success, rtol=0, atol=1e-9)
        np.testing.assert_allclose(scored.precision, precision, rtol=0, atol=1e-9)
        # got10k's GOT-10k experiment leaves the first row out: ours by default
        success_skip, precision_skip = experiment._calc_curves(*experiment._calc_metrics(pred[1:], gt[1:]))
        skipped = sequence_curves(pred, gt)
        np.testing.assert_allclose(skipped.success, success_skip, rtol=0, atol=1e-9)
        np.testing.assert_allclose(skipped.precision, precision_skip, rtol=0, atol=1e-9)
        ours.append(scored)
        theirs.append((success, precision))
    overall = mean_curves(ours)
    success_mean = np.mean([s for s, _ in theirs], axis=0)
    precision_mean = np.mean([p for _, p in theirs], axis=0)
    assert abs(overall.success_score - np.mean(success_mean)) <= 1e-9
    assert abs(overall.precision_at_20 - precision_mean[20]) <= 1e-9
    assert abs(overall.success_rate - success_mean[21 // 2]) <= 1e-9


def otb_fixture(root, sequences):
    """``root/<Name>/img/0001.jpg ...`` and ``groundtruth_rect.txt`` (1-based, as OTB): got10k's OTB layout."""
    import cv2

    for sequence in sequences:
        folder = root / sequence.name
        (folder / "img").mkdir(parents=True)
        for k in range(len(sequence.groundtruth)):
            cv2.imwrite(str(folder / "img" / f"{k + 1:04d}.jpg"), np.zeros((8, 8, 3), np.uint8))
        np.savetxt(folder / "groundtruth_rect.txt", sequence.groundtruth + [1, 1, 0, 0], fmt="%g", delimiter=",")
    return root


def test_got10ks_own_report_over_our_export_gives_our_numbers(tmp_path):
    from got10k.datasets import OTB

    from siamevent.data.sequence import Dataset, Sequence
    from test_baselines import moving_square_events

    data = tmp_path / "data"
    rng = np.random.default_rng(7)
    for seed, name in enumerate(OTB_NAMES):
        gt = np.column_stack([20 + np.arange(12.0), np.full(12, 28.0), np.full(12, 16.0), np.full(12, 16.0)])
        gt[1:, :2] += rng.normal(0, 0.4, (11, 2))
        Sequence.create(data / name, moving_square_events(seed=seed, steps=12), gt, np.arange(1, 13) * 10_000,
                        {"source": "test"})
    out = tmp_path / "out"
    tracker = "outside_trackers:Replay"
    assert main(["evaluate", "--dataset", str(data), "--trackers", tracker, "--out", str(out), "--workers", "1",
                 "--first-row", "gt", "--export", "got10k"]) == 0
    exported = json.loads((out / "got10k" / "performance.json").read_text())
    ours = json.loads((out / "results.json").read_text())["trackers"][tracker]
    first = (out / "got10k" / tracker / f"{OTB_NAMES[0]}.txt").read_text().splitlines()[0]
    assert first == ",".join(f"{v:.3f}" for v in Dataset(data)[OTB_NAMES[0]].groundtruth[0] + [1, 1, 0, 0])

    # pysot's Video.load_tracker (STVIR/pysot toolkit/datasets/video.py) reads each line as
    # list(map(float, line.strip().split(','))): the same files, 1-based, one row per GT row
    for name in OTB_NAMES:
        lines = (out / "got10k" / tracker / f"{name}.txt").read_text().splitlines()
        pysot_boxes = np.array([list(map(float, line.strip().split(","))) for line in lines])
        np.testing.assert_allclose(pysot_boxes[1:] - [1, 1, 0, 0],
                                   np.round(Dataset(data)[name].groundtruth[1:] + [20.0004, 0, 0, 0] *
                                            (np.arange(1, 12) % 2)[:, None], 3), atol=1e-9)
    experiment = got10k_experiment()
    experiment.dataset = OTB(str(otb_fixture(tmp_path / "otb", Dataset(data))), 2015, download=False)
    experiment.result_dir = str(out / "got10k")
    experiment.report_dir = str(tmp_path / "reports")
    reported = experiment.report([tracker])[tracker]

    for key in ("success_score", "precision_score", "success_rate", "speed_fps"):
        assert abs(reported["overall"][key] - exported[tracker]["overall"][key]) <= 1e-6, key
        for name in OTB_NAMES:
            assert abs(reported["seq_wise"][name][key] - exported[tracker]["seq_wise"][name][key]) <= 1e-6, key
    for key in ("success_curve", "precision_curve"):
        np.testing.assert_allclose(reported["overall"][key], exported[tracker]["overall"][key], rtol=0, atol=1e-6)
    # the paper keys of results.json, scored with got10k's first-row rule, hold the same numbers
    assert abs(ours["overall"]["success_score"] - reported["overall"]["success_score"]) <= 1e-6
    assert abs(ours["overall"]["precision_20"] - reported["overall"]["precision_score"]) <= 1e-6
    assert abs(ours["overall"]["success_rate"] - reported["overall"]["success_rate"]) <= 1e-6
    assert reported["overall"]["speed_fps"] > 0  # got10k found the times/ files
