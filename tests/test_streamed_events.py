"""Windowed event readers: the same windows, hence the same boxes, as reading the whole file."""

from __future__ import annotations

import numpy as np
import pytest

from siamevent.data.sequence import Sequence
from siamevent.errors import TrackingError
from siamevent.events.container import EventStream
from siamevent.events.io import read_events, write_events
from siamevent.events.streamed import ChunkedEventSource, HDF5EventSource, open_event_source
from test_tracker import make_tracker, moving_square


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    root = tmp_path_factory.mktemp("streamed")
    stream, boxes, ts = moving_square(num_steps=12)
    write_events(stream, root / "events.h5")
    write_events(stream, root / "events.txt")
    Sequence.create(root / "seq", stream, boxes, ts, {"source": "test"})
    return {"root": root, "stream": stream, "boxes": boxes, "ts": ts}


def sources(recording):
    root = recording["root"]
    return [HDF5EventSource(root / "events.h5"), open_event_source(root / "seq"),
            ChunkedEventSource(root / "events.h5", chunk_size=97),  # many chunk boundaries
            ChunkedEventSource(root / "events.txt", chunk_size=1000)]


def test_windows_equal_slices_of_the_whole_stream(recording):
    stream = recording["stream"]
    edges = np.linspace(stream.t_first - 5, stream.t_last + 5, 15).astype(np.int64)
    for source in sources(recording):
        assert source.sensor_size == stream.sensor_size
        for t0, t1 in zip(edges[:-1], edges[1:]):
            np.testing.assert_array_equal(source.slice_time_right_closed(t0, t1).events,
                                          stream.slice_time_right_closed(t0, t1).events)
            end = source.search_time(t1, "right")
            assert end == stream.search_time(t1, "right")
            np.testing.assert_array_equal(source.events[max(end - 50, 0):end], stream.events[max(end - 50, 0):end])
        assert (len(source), source.t_first, source.t_last) == (len(stream), stream.t_first, stream.t_last)


@pytest.mark.parametrize("window_mode", ["since_last", "duration", "count"])
def test_streamed_tracking_gives_the_in_memory_boxes(recording, window_mode):
    stream, boxes, ts = recording["stream"], recording["boxes"], recording["ts"]
    overrides = {"window_mode": window_mode, "window_event_count": 300, "window_duration_us": 30_000}
    in_memory = make_tracker(**overrides)
    expected = in_memory.collect(in_memory.track(stream, boxes[0], ts)).boxes
    for source in sources(recording):
        tracker = make_tracker(**overrides)
        np.testing.assert_array_equal(tracker.collect(tracker.track(source, boxes[0], ts)).boxes, expected)
    whole = make_tracker(**overrides).track_sequence(Sequence(recording["root"] / "seq"))
    streamed = make_tracker(**overrides).track_sequence(Sequence(recording["root"] / "seq", stream_events=True))
    np.testing.assert_array_equal(streamed.boxes, whole.boxes)


def test_forward_reader_refuses_to_go_back(recording):
    stream = recording["stream"]
    source = ChunkedEventSource(recording["root"] / "events.h5", chunk_size=50)
    middle = int(stream.t[len(stream) // 2])
    source.slice_time_right_closed(middle, middle + 10_000)
    with pytest.raises(TrackingError, match="only goes forward"):
        source.slice_time_right_closed(stream.t_first - 1, middle)


def test_forward_reader_keeps_the_history_a_search_reach_needs(recording):
    stream, boxes, ts = recording["stream"], recording["boxes"], recording["ts"]
    reach = {"max_search_density": 2.0, "search_reach_us": 50_000}
    in_memory = make_tracker(**reach)
    expected = in_memory.collect(in_memory.track(stream, boxes[0], ts)).boxes
    keeping = ChunkedEventSource(recording["root"] / "events.txt", chunk_size=100, history_us=50_000)
    tracker = make_tracker(**reach)
    np.testing.assert_array_equal(tracker.collect(tracker.track(keeping, boxes[0], ts)).boxes, expected)
    assert len(keeping._buffer) < len(stream) / 2  # it still forgets what no window can need
    forgetting = ChunkedEventSource(recording["root"] / "events.txt", chunk_size=100)
    tracker = make_tracker(**reach)
    with pytest.raises(TrackingError, match="only goes forward"):
        tracker.collect(tracker.track(forgetting, boxes[0], ts))


def test_forward_reader_keeps_the_history_across_a_gap_in_the_events(recording, tmp_path):
    # a sparse stream: the window after the first event is empty, and the next event comes much
    # later. The reader took its history from that later event's time and forgot the first one,
    # which the next search reach still needed ("a window at t=-200000 us ... only goes forward")
    stream, boxes, ts = recording["stream"], recording["boxes"], recording["ts"]
    late = stream.events[stream.t > ts[6]].copy()
    sparse = EventStream(np.concatenate([stream.events[:1], late]), stream.width, stream.height)
    write_events(sparse, tmp_path / "sparse.txt")
    reach = {"max_search_density": 2.0, "search_reach_us": 50_000}
    in_memory = make_tracker(**reach)
    expected = in_memory.collect(in_memory.track(sparse, boxes[0], ts)).boxes
    source = ChunkedEventSource(tmp_path / "sparse.txt", chunk_size=100, history_us=50_000)
    tracker = make_tracker(**reach)
    np.testing.assert_array_equal(tracker.collect(tracker.track(source, boxes[0], ts)).boxes, expected)


def test_sources_match_read_events_on_real_files(shared_data):
    path = shared_data / "events" / "aedat2" / "jaer_dvs128_pen_short.aedat"
    whole = read_events(path)
    source = open_event_source(path)
    assert isinstance(source, ChunkedEventSource)
    t = whole.t
    for k in range(1, 6):
        t0, t1 = int(t[len(t) * (k - 1) // 6]), int(t[len(t) * k // 6])
        np.testing.assert_array_equal(source.slice_time_right_closed(t0, t1).events,
                                      whole.slice_time_right_closed(t0, t1).events)
