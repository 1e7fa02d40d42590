"""Event container, readers and writers."""

from siamevent.events.container import (
    EVENT_DTYPE,
    EventStream,
    empty_events,
    from_tonic,
    to_tonic,
)

__all__ = ["EVENT_DTYPE", "EventStream", "empty_events", "from_tonic", "to_tonic"]
