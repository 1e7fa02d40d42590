"""Event representations: torch modules for training and numba fast paths for inference.

Every representation takes events in the coordinates of its H x W output grid
(see :mod:`siamevent.representations.batch` for the exact input convention).
"""

from siamevent.representations.fast import FastEmbedder, embed_fast
from siamevent.representations.kernels import KernelTable, trilinear_kernel
from siamevent.representations.registry import REPRESENTATIONS, RepresentationConfig, make_representation
from siamevent.representations.est import EventSpikeTensor
from siamevent.representations.images import EventCountImage, PolarityCountImage
from siamevent.representations.voxel import VoxelGrid

__all__ = [
    "REPRESENTATIONS",
    "EventCountImage",
    "EventSpikeTensor",
    "FastEmbedder",
    "KernelTable",
    "PolarityCountImage",
    "RepresentationConfig",
    "VoxelGrid",
    "embed_fast",
    "make_representation",
    "trilinear_kernel",
]
