"""Results in got10k-toolkit's OTB layout, read unchanged by got10k's ``ExperimentOTB.report()``
and pysot's ``OPEBenchmark``.

``export_got10k(folder, results, groundtruth)`` writes::

    folder/<tracker>/<sequence>.txt              x,y,w,h, 1-based (OTB's frame), %.3f, comma-separated
    folder/<tracker>/times/<sequence>_time.txt   seconds per row, %.8f (row 0 = init)
    folder/performance.json                      got10k's report of those files

``performance.json`` has got10k's keys with got10k's meanings, computed as its
``ExperimentOTB.report`` computes them: the first row scored as the GT box, every row
counted; ``precision_score`` is the precision at 20 px; ``success_rate`` the success at
IoU 0.5; ``speed_fps`` the mean of ``1 / time`` over a sequence's rows (init included), then
over sequences, -1 without times; plus the 21-point ``success_curve`` and 51-point
``precision_curve``. Rows whose GT is NaN are left out (got10k's OTB report counts them as
failures; OTB has none).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from siamevent.evaluation.metrics import PRECISION_AT_PX, apply_first_row, mean_curves, sequence_curves
from siamevent.evaluation.result_files import write_result_boxes, write_times
from siamevent.io_utils import atomic_write_text

#: got10k's OTB frame: its boxes and pysot's start at pixel 1
EXPORT_BOX_ORIGIN = 1
PERFORMANCE_FILE = "performance.json"


def got10k_speed(times) -> float:
    """got10k's per-sequence speed: the mean of ``1 / t`` over the rows with ``t > 0``; 0 for none."""
    if times is None:
        return 0.0
    times = np.asarray(times, dtype=np.float64)
    times = times[times > 0]
    return float(np.mean(1.0 / times)) if len(times) else 0.0


def _entry(curves, speed: float) -> dict:
    return {"success_curve": curves.success.tolist(), "precision_curve": curves.precision.tolist(),
            "success_score": curves.success_score, "precision_score": float(curves.precision[PRECISION_AT_PX]),
            "success_rate": curves.success_rate, "speed_fps": speed if speed > 0 else -1}


def got10k_performance(results: dict[str, dict[str, tuple]], groundtruth: dict[str, np.ndarray]) -> dict:
    """``{tracker: {"overall": ..., "seq_wise": {sequence: ...}}}`` as got10k's report writes it.

    ``results[tracker][sequence]`` is ``(boxes 0-based, seconds per row or None)``.
    """
    performance = {}
    for tracker, sequences in results.items():
        per_sequence, speeds = {}, []
        for name, (boxes, times) in sequences.items():
            gt = groundtruth[name]
            pred = apply_first_row(boxes, gt, "gt")
            curves = sequence_curves(pred, gt, skip_first=False)
            speeds.append(got10k_speed(times))
            per_sequence[name] = (curves, speeds[-1])
        overall = mean_curves([c for c, _ in per_sequence.values()])
        nonzero = np.count_nonzero(speeds)
        performance[tracker] = {
            "overall": _entry(overall, float(np.sum(speeds) / nonzero) if nonzero else -1),
            "seq_wise": {name: _entry(c, s) for name, (c, s) in per_sequence.items()},
        }
    return performance


def export_got10k(folder, results: dict[str, dict[str, tuple]], groundtruth: dict[str, np.ndarray]) -> Path:
    """Write ``results`` (see :func:`got10k_performance`) in got10k's OTB layout; returns the report's path."""
    folder = Path(folder)
    for tracker, sequences in results.items():
        for name, (boxes, times) in sequences.items():
            shifted = np.asarray(boxes, dtype=np.float64).copy()
            shifted[:, :2] += EXPORT_BOX_ORIGIN
            write_result_boxes(folder / tracker / f"{name}.txt", shifted)
            if times is not None:
                write_times(folder / tracker / "times" / f"{name}_time.txt", times, decimals=8)
    report = folder / PERFORMANCE_FILE
    atomic_write_text(report, json.dumps(got10k_performance(results, groundtruth), indent=4) + "\n")
    return report
