"""ESIM-style event simulator, optical-flow upsampling, target edge initialisation, N-merged blur."""

from siamevent.simulator.blur import RollingMerger, merge_frames
from siamevent.simulator.config import SimulatorConfig
from siamevent.simulator.edge_init import target_edge_events
from siamevent.simulator.esim import EventSimulator, simulate_frames, to_grayscale
from siamevent.simulator.upsample import (
    DEFAULT_UPSAMPLE_FPS,
    interpolate_between,
    should_upsample,
    upsample_frames,
)

__all__ = [
    "DEFAULT_UPSAMPLE_FPS",
    "EventSimulator",
    "RollingMerger",
    "SimulatorConfig",
    "interpolate_between",
    "merge_frames",
    "should_upsample",
    "simulate_frames",
    "target_edge_events",
    "to_grayscale",
    "upsample_frames",
]
