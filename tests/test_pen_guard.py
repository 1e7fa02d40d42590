"""Guard on a real sensor: after the pen leaves the jAER DVS128 view, the track says so and stays on the sensor."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest


from siamevent.tracking.confidence import visible_fraction

REPO_ROOT = Path(__file__).resolve().parents[1]
GUARD = REPO_ROOT / "benchmarks" / "guards" / "jaer_pen" / "score_pen.py"


def load_guard():
    spec = importlib.util.spec_from_file_location("score_pen", GUARD)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_labels_mark_two_visits_of_the_pen():
    t_us, boxes, in_view = load_guard().read_labels()
    assert len(t_us) == 61 and np.all(np.diff(t_us) == 100_000)
    assert np.all(np.isfinite(boxes[in_view])) and np.all(np.isnan(boxes[~in_view]))
    assert [tuple(s) for s in load_guard().stretches(in_view)] == [(19, 26), (37, 45)]


@pytest.mark.slow
def test_after_the_pen_leaves_the_box_is_lost_or_uncertain_and_on_the_sensor(shared_data):
    guard = load_guard()
    recording = shared_data / "events" / "aedat2" / "jaer_dvs128_pen_short.aedat"
    boxes, labels, in_view = guard.track_pen(recording, num_threads=1)
    for start, stop in guard.stretches(~in_view):
        # the first row out of view may still see the pen's last events
        for k in range(start + 1, stop):
            assert boxes[k].state in ("lost", "uncertain"), (k, boxes[k])
        assert all(visible_fraction(boxes[k], (128, 128)) >= 0.5 for k in range(start, stop))
        assert all(visible_fraction(boxes[k], (128, 128)) == pytest.approx(1.0)
                   for k in range(start, stop) if boxes[k].state == "lost")
    assert sum(b.state == "lost" for b, seen in zip(boxes, in_view) if not seen) > 0.8 * (~in_view).sum()
