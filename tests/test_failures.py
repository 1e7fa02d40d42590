"""The failure analysis of ``evaluate``: where a box is lost, whether it recovers, whether the state said so."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_evaluate_cli import make_dataset

from siamevent.cli import main
from siamevent.evaluation.failures import (LOST_IOU, SequenceFailure, average_precision, loss_scores,
                                           sequence_failure, summarise)

GT = np.array([[10.0 + k, 20.0, 10.0, 10.0] for k in range(40)])
FAR = [200.0, 200.0, 10.0, 10.0]


def test_a_track_that_never_leaves_the_target_is_never_lost():
    failure = sequence_failure(GT, GT)
    assert failure == SequenceFailure(None, False, 0.0, 40, None) and not failure.lost_early


def test_the_first_lost_row_and_a_recovery():
    boxes = GT.copy()
    boxes[2:6] = FAR  # lost at row 2, back from row 6 on
    failure = sequence_failure(boxes, GT)
    assert failure.first_lost_row == 2 and failure.recovered and not failure.lost_early
    assert failure.lost_for_good_row is None
    assert failure.lost_fraction == pytest.approx(4 / 39)  # the init row is not scored


def test_a_blip_then_a_loss_for_good_is_lost_from_the_second_loss():
    boxes = GT.copy()
    boxes[2] = FAR
    boxes[10:] = FAR
    boxes[30:33] = GT[30:33]  # three rows back on the target are no recovery
    failure = sequence_failure(boxes, GT)
    assert (failure.first_lost_row, failure.recovered, failure.lost_for_good_row) == (2, True, 10)
    assert not failure.lost_early  # row 10 of 40 is past the first tenth


def test_a_loss_in_the_first_tenth_never_recovered_is_an_early_loss():
    boxes = GT.copy()
    boxes[3:] = FAR
    boxes[20:22] = GT[20:22]  # two rows back on the target are no recovery
    failure = sequence_failure(boxes, GT)
    assert failure.first_lost_row == failure.lost_for_good_row == 3 and not failure.recovered and failure.lost_early
    late = GT.copy()
    late[30:] = FAR
    assert not sequence_failure(late, GT).lost_early  # lost, but not early


def test_rows_without_ground_truth_are_not_scored():
    gt, boxes = GT.copy(), GT.copy()
    gt[1:4] = np.nan  # out of view
    boxes[1:4] = FAR
    assert sequence_failure(boxes, gt).first_lost_row is None


def test_average_precision():
    positives = np.array([1, 0, 1, 0, 0], bool)
    assert average_precision([5, 4, 3, 2, 1], positives) == pytest.approx((1 + 2 / 3) / 2)
    assert average_precision([1, 2, 3, 4, 5], [0, 0, 0, 1, 1]) == pytest.approx(1.0)
    assert average_precision(np.zeros(5), positives) == pytest.approx(0.4)  # one tie: the base rate
    assert np.isnan(average_precision([1, 2], [False, False]))


def test_the_summary_counts_early_losses_and_scores_the_state():
    boxes = GT.copy()
    boxes[3:] = FAR
    confidence = np.where(np.arange(40) >= 3, 0.1, 0.9)
    states = np.where(np.arange(40) >= 3, "lost", "tracked").astype(object)
    failures = {"kept": sequence_failure(GT, GT), "dropped": sequence_failure(boxes, GT)}
    predictions = [loss_scores(GT, GT, np.full(40, 0.9), np.full(40, "tracked", dtype=object)),
                   loss_scores(boxes, GT, confidence, states)]
    summary = summarise(failures, predictions)
    assert summary["lost_early_never_recovered"] == 1 and summary["lost_early_sequences"] == ["dropped"]
    assert summary["state_average_precision"] == pytest.approx(1.0)
    assert summary["confidence_average_precision"] == pytest.approx(1.0)
    assert summary["lost_rows_share"] == pytest.approx(37 / 78)
    assert summary["state_counts"] == {"tracked": 41, "uncertain": 0, "lost": 37}
    assert LOST_IOU == 0.1


def test_evaluate_reports_the_failure_analysis_and_writes_the_states(tmp_path):
    dataset = make_dataset(tmp_path / "data")
    out = tmp_path / "out"
    assert main(["evaluate", "--dataset", str(dataset), "--trackers", "csrt-frames", "--out", str(out),
                 "--workers", "1"]) == 0
    analysis = json.loads((out / "results.json").read_text())["trackers"]["csrt-frames"]["failure_analysis"]
    assert set(analysis["sequences"]) == {"alpha", "beta"}
    assert analysis["summary"]["sequences"] == 2 and analysis["summary"]["lost_early_never_recovered"] == 0
    assert analysis["sequences"]["alpha"]["first_lost_row"] is None  # a bright square on black
    rows = (out / "csrt-frames" / "alpha_state.txt").read_text().splitlines()
    assert len(rows) == 10 and rows[0] == "1.0000,tracked"
