"""Metrics against hand-computed values (got10k / OTB semantics)."""

import numpy as np
import pytest

from siamevent.evaluation.metrics import (
    PAPER_PRECISION_THRESHOLDS,
    SUCCESS_THRESHOLDS,
    center_error,
    evaluate_boxes,
    iou,
    mean_curves,
    normalized_center_error,
    precision_curve,
    sequence_curves,
    success_curve,
)


def test_iou_hand_computed():
    a = np.array([[0, 0, 10, 10], [0, 0, 10, 10], [0, 0, 10, 10], [0, 0, 4, 4]], float)
    b = np.array([[5, 5, 10, 10], [0, 0, 10, 10], [20, 20, 5, 5], [1, 1, 2, 2]], float)
    np.testing.assert_allclose(iou(a, b), [25 / 175, 1.0, 0.0, 4 / 16], atol=1e-12)


def test_iou_of_nan_prediction_is_zero():
    assert iou([[np.nan] * 4], [[0, 0, 10, 10]])[0] == 0.0


def test_center_error_uses_x_plus_half_width():
    # centres (5, 5) and (3+6, 4+4) -> offset (4, 3) -> 5 px
    assert center_error([[0, 0, 10, 10]], [[3, 4, 12, 8]])[0] == pytest.approx(5.0)


def test_success_curve_counts_strictly_greater():
    ious = np.array([0.5])
    curve = success_curve(ious)
    assert curve[10] == 0.0  # threshold 0.5: 0.5 is not > 0.5
    assert curve[9] == 1.0  # threshold 0.45
    # [0,0,10,10] vs [0,0,10,20]: IoU exactly 0.5 -> thresholds 0..0.45 pass, 10 of 21
    scores = evaluate_boxes(np.array([[0, 0, 1, 1], [0, 0, 10, 10]]), np.array([[0, 0, 1, 1], [0, 0, 10, 20]]))
    assert scores.success_score == pytest.approx(10 / 21)
    assert scores.success_rate == 0.0


def test_precision_counts_at_most_threshold():
    curve = precision_curve([20.0])
    assert curve[20] == 1.0 and curve[19] == 0.0
    pred = np.array([[0, 0, 10, 10], [20, 0, 10, 10], [21, 0, 10, 10]], float)
    gt = np.array([[0, 0, 10, 10]] * 3, float)
    assert evaluate_boxes(pred, gt).precision_20 == pytest.approx(0.5)  # init row skipped; 20 ok, 21 not


def test_normalized_precision_divides_by_gt_size_per_axis():
    # offset (5, 0) on a GT of width 10 -> 0.5: only the last threshold (0.5) passes, 1 of 51
    err = normalized_center_error([[5, 0, 10, 20]], [[0, 0, 10, 20]])
    assert err[0] == pytest.approx(0.5)
    scores = evaluate_boxes([[0, 0, 10, 20], [5, 0, 10, 20]], [[0, 0, 10, 20], [0, 0, 10, 20]])
    assert scores.normalized_precision == pytest.approx(1 / 51)


def test_paper_precision_score_uses_diagonal():
    # GT 30x40 -> diagonal 50; error 25 -> 0.5; thresholds 0.5..1.0 pass: 26 of 51
    assert len(PAPER_PRECISION_THRESHOLDS) == 51
    scores = evaluate_boxes([[0, 0, 30, 40], [15, 20, 30, 40]], [[0, 0, 30, 40], [0, 0, 30, 40]])
    assert scores.precision_score == pytest.approx(26 / 51)


def test_nan_gt_rows_and_first_row_are_skipped():
    gt = np.array([[0, 0, 10, 10], [np.nan] * 4, [0, 0, 10, 10]])
    pred = np.array([[50, 50, 10, 10], [0, 0, 10, 10], [0, 0, 10, 10]])
    skipped = sequence_curves(pred, gt)
    assert skipped.num_frames == 1 and skipped.success_rate == 1.0
    assert skipped.success_score == pytest.approx(20 / 21)  # IoU 1 is not > threshold 1.0
    kept = sequence_curves(pred, gt, skip_first=False)
    assert kept.num_frames == 2 and kept.success_rate == 0.5


def test_mean_curves_weights_sequences_equally():
    gt = np.array([[0, 0, 10, 10]] * 5, float)
    perfect = sequence_curves(gt, gt)
    lost = sequence_curves(gt[:2] + [100, 100, 0, 0], gt[:2])
    assert perfect.num_frames == 4 and lost.num_frames == 1
    assert mean_curves([perfect, lost]).success_rate == pytest.approx(0.5)
    assert np.allclose(mean_curves([perfect]).success, np.where(SUCCESS_THRESHOLDS < 1, 1.0, 0.0))


def test_tre_segment_starts_skip_rows_without_a_box():
    from siamevent.evaluation.protocol import Protocol, Run, segment_starts

    gt = np.tile([10.0, 10.0, 5.0, 5.0], (100, 1))
    assert segment_starts(gt, 4) == [0, 25, 50, 75]
    assert Protocol().runs(gt) == [Run()] and [r.start_row for r in Protocol("tre", 4).runs(gt)] == [0, 25, 50, 75]
    gt[25:30] = np.nan  # the second segment starts at its first row with a box
    gt[50:75] = np.nan  # the third has none: no run starts there
    assert segment_starts(gt, 4) == [0, 30, 75]
    assert segment_starts(gt[:3], 8) == [0, 1]  # more segments than rows; none starts on the last row


def test_pooled_curves_drop_each_runs_init_row_and_pool_the_rest():
    from siamevent.evaluation.metrics import pooled_curves

    gt = np.array([[0, 0, 10, 10]] * 6, float)
    good, bad = gt.copy(), gt + [20, 0, 0, 0]
    pooled = pooled_curves([(good, gt), (bad[3:], gt[3:])])
    assert pooled.num_frames == 5 + 2
    assert pooled.success_score == pytest.approx(sequence_curves(np.vstack([good[1:], bad[4:]]),
                                                                 np.vstack([gt[1:], gt[4:]]), skip_first=False).success_score)


def test_sre_init_boxes_shift_by_a_tenth_scale_about_the_centre_and_stay_in_the_image():
    from siamevent.evaluation.protocol import SRE_SHIFTS, Protocol, shifted_box

    box = np.array([20.0, 30.0, 10.0, 20.0])
    assert np.allclose(shifted_box(box, "left", (100, 100)), [19, 30, 10, 20])
    assert np.allclose(shifted_box(box, "bottom_right", (100, 100)), [21, 32, 10, 20])
    assert np.allclose(shifted_box(box, "scale_1.2", (100, 100)), [19, 28, 12, 24])
    assert np.allclose(shifted_box(box, "scale_0.8", (100, 100)), [21, 32, 8, 16])
    assert np.allclose(shifted_box([0, 0, 10, 10], "top_left", (100, 100)), [0, 0, 9, 9])  # clipped
    runs = Protocol("sre").runs(np.tile(box, (5, 1)))
    assert [r.shift for r in runs] == [name for name, _, _ in SRE_SHIFTS] and len(runs) == 12
    assert {r.start_row for r in runs} == {0} and runs[0].stem("seq") == "seq_sre_left"
