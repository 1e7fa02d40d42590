import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from siamevent.errors import EventValidationError
from siamevent.events import EVENT_DTYPE, EventStream, from_tonic, to_tonic


def make(n=100, w=64, h=48, seed=0):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, 10_000, n))
    return EventStream.from_arrays(rng.integers(0, w, n), rng.integers(0, h, n), t, rng.integers(0, 2, n), w, h)


def test_dtype_and_fields():
    s = make()
    assert s.events.dtype == EVENT_DTYPE
    assert s.x.dtype == np.uint16 and s.t.dtype == np.int64 and s.p.dtype == np.uint8
    assert s.sensor_size == (64, 48)


def test_polarity_plus_minus_one_maps_to_zero_one():
    s = EventStream.from_arrays([0, 1], [0, 0], [0, 1], [-1, 1], 2, 1)
    assert s.p.tolist() == [0, 1]


def test_unsorted_raises_or_sorts_with_warning():
    with pytest.raises(EventValidationError, match="'t' decreases at event 1"):
        EventStream.from_arrays([0, 1], [0, 0], [5, 3], [0, 1], 2, 1)
    with pytest.warns(UserWarning, match="not sorted"):
        s = EventStream.from_arrays([0, 1], [0, 0], [5, 3], [0, 1], 2, 1, sort=True)
    assert s.t.tolist() == [3, 5] and s.x.tolist() == [1, 0]


@pytest.mark.parametrize(
    "x,y,t,match",
    [
        ([0, 5], [0, 0], [0, 1], "outside the sensor width"),
        ([0, -1], [0, 0], [0, 1], "'x' is negative"),
        ([0, 1], [0, 9], [0, 1], "outside the sensor height"),
        ([0.0, np.nan], [0, 0], [0, 1], "non-finite"),
        ([0, 1], [0, 0], [0.0, np.inf], "non-finite"),
    ],
)
def test_bad_values(x, y, t, match):
    with pytest.raises(EventValidationError, match=match):
        EventStream.from_arrays(x, y, t, [0, 1], 4, 4)


def test_slice_crop_concat():
    s = make(1000)
    part = s.slice_time(2000, 5000)
    assert np.all((part.t >= 2000) & (part.t < 5000))
    assert len(part) == np.count_nonzero((s.t >= 2000) & (s.t < 5000))
    roi = s.crop(10, 5, 30, 20, shift=True)
    assert roi.sensor_size == (20, 15)
    assert len(roi) == np.count_nonzero((s.x >= 10) & (s.x < 30) & (s.y >= 5) & (s.y < 20))
    a, b = s.slice_time(0, 5000), s.slice_time(5000, 10_001)
    assert np.array_equal(EventStream.concatenate([a, b]).events, s.events)
    with pytest.raises(EventValidationError, match="overlap"):
        EventStream.concatenate([b, a])


def test_windows_cover_everything():
    s = make(1000)
    by_dur = list(s.iter_windows_by_duration(700))
    assert sum(len(w) for w in by_dur) == len(s)
    by_count = list(s.iter_windows_by_count(128))
    assert [len(w) for w in by_count[:-1]] == [128] * (len(by_count) - 1)
    assert sum(len(w) for w in by_count) == len(s)


def test_tonic_roundtrip():
    s = make()
    arr, size = to_tonic(s)
    assert size == (64, 48, 2) and arr.dtype["p"] == np.bool_
    back = from_tonic(arr, size)
    assert np.array_equal(back.events, s.events)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.integers(0, 10_000), min_size=0, max_size=200),
    st.integers(-10, 10_010),
    st.integers(-10, 10_010),
)
def test_slice_time_matches_mask(times, t0, t1):
    t = np.sort(np.array(times, dtype=np.int64))
    n = len(t)
    s = EventStream.from_arrays(np.zeros(n, int), np.zeros(n, int), t, np.ones(n, int), 1, 1)
    got = s.slice_time(t0, t1).t
    assert np.array_equal(got, t[(t >= t0) & (t < t1)])
    got_rc = s.slice_time_right_closed(t0, t1).t
    assert np.array_equal(got_rc, t[(t > t0) & (t <= t1)])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 50), min_size=0, max_size=100), st.integers(-5, 55))
def test_search_time_equals_numpy_searchsorted_on_both_sides(times, value):
    t = np.sort(np.array(times, dtype=np.int64))
    n = len(t)
    s = EventStream.from_arrays(np.zeros(n, int), np.zeros(n, int), t, np.ones(n, int), 1, 1)
    for side in ("left", "right"):
        assert s.search_time(value, side) == int(np.searchsorted(t, value, side))
