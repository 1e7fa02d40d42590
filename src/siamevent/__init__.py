"""siamevent: event-camera object tracking with Siamese networks (Chae, Wang, Yoon 2021).

Subpackages follow the data flow, one direction only:

events -> representations -> simulator / data -> models -> training
       -> tracking -> evaluation <- baselines

Heavy modules (torch, numba) are imported by the subpackages that need them,
so ``import siamevent`` and ``siamevent info`` stay fast.
"""

from siamevent.errors import SiamEventError

# the one place the version is written: pyproject.toml reads it, `siamevent --version` shows it
__version__ = "0.2.0"

__all__ = ["SiamEventError", "__version__"]
