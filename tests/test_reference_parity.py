"""Every recording in shared/data/events/reference.json decodes to exactly its reference figures."""

from __future__ import annotations

import json

import numpy as np

from siamevent.events.io import describe_events, read_events

FIGURES = (
    "num_events", "t_first_us", "t_last_us", "num_positive", "sum_x", "sum_y", "sum_t_minus_first", "width", "height"
)


def reference(shared_data) -> dict:
    return json.loads((shared_data / "events" / "reference.json").read_text())


def decoded_figures(stream) -> dict:
    figures = stream.summary()
    figures["sum_t_minus_first"] = int((stream.t - stream.t[0]).sum(dtype=np.int64)) if len(stream) else 0
    return figures


def mismatches(expected: dict, decoded: dict) -> dict:
    return {
        key: {"decoded": decoded[key], "reference": expected[key]}
        for key in FIGURES
        if expected.get(key) is not None and decoded[key] != expected[key]
    }


def test_reference_lists_every_format(shared_data):
    suffixes = {name.rsplit(".", 1)[-1] for name in reference(shared_data)}
    assert suffixes == {"es", "aedat4", "raw", "dat", "aedat", "txt"}


def test_full_read_matches_reference_figures(shared_data):
    failures = {}
    for relative, expected in reference(shared_data).items():
        stream = read_events(shared_data / "events" / relative)
        assert np.all(np.diff(stream.t) >= 0) == expected["t_monotonic"]
        bad = mismatches(expected, decoded_figures(stream))
        if bad:
            failures[relative] = bad
    assert failures == {}


def test_chunked_summary_matches_reference_figures(shared_data):
    failures = {}
    for relative, expected in reference(shared_data).items():
        bad = mismatches(expected, describe_events(shared_data / "events" / relative, chunk_size=100_000))
        if bad:
            failures[relative] = bad
    assert failures == {}


def test_event_stream_keeps_the_reset_burst(shared_data):
    stream = read_events(shared_data / "events" / "es" / "faery_dvs.es")
    assert int(np.count_nonzero(stream.t < 1000)) == 76_785
