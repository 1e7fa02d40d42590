"""The TrackedBox contract: a box that unpacks as four floats and carries confidence and state."""

import pickle

import numpy as np
import pytest

from siamevent.errors import TrackingError
from siamevent.tracking.base import STATES, TrackedBox, TrackResult, as_tracked_box


def test_a_tracked_box_unpacks_and_compares_as_a_plain_box():
    box = TrackedBox((1, 2, 3, 4), 0.7, "uncertain")
    x, y, w, h = box
    assert (x, y, w, h) == (1.0, 2.0, 3.0, 4.0)
    assert box == (1.0, 2.0, 3.0, 4.0)
    assert box.confidence == pytest.approx(0.7) and box.state == "uncertain"
    again = pickle.loads(pickle.dumps(box))
    assert again == box and again.confidence == box.confidence and again.state == "uncertain"


def test_a_plain_box_gets_no_confidence_and_the_tracked_state():
    box = as_tracked_box((1, 2, 3, 4))
    assert np.isnan(box.confidence) and box.state == "tracked"
    assert as_tracked_box(box) is box


def test_bad_boxes_and_states_are_refused():
    with pytest.raises(TrackingError, match="4 values"):
        TrackedBox((1, 2, 3))
    with pytest.raises(TrackingError, match="unknown tracking state"):
        TrackedBox((1, 2, 3, 4), 0.5, "gone")
    assert STATES == ("tracked", "uncertain", "lost")


def test_a_track_result_carries_confidence_and_states_per_row():
    rows = [(0, TrackedBox((0, 0, 2, 2), 1.0, "tracked"), 0.1), (10, (1, 1, 2, 2), 0.1),
            (20, TrackedBox((2, 2, 2, 2), 0.1, "lost"), 0.1)]
    result = TrackResult.from_rows(rows)
    assert result.boxes.shape == (3, 4)
    assert result.confidence[0] == 1.0 and np.isnan(result.confidence[1]) and result.confidence[2] == 0.1
    assert list(result.states) == ["tracked", "tracked", "lost"]
    bare = TrackResult(boxes=np.zeros((2, 4)), timestamps_us=np.arange(2), compute_s=np.zeros(2))
    assert np.isnan(bare.confidence).all() and list(bare.states) == ["tracked", "tracked"]
