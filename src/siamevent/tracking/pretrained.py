"""The weights shipped inside the package: ``siamevent/weights/<preset>/model.pt``.

Nothing is downloaded: the trained checkpoints are committed with the package
(``pyproject.toml`` lists ``weights/**`` as package data), so ``siamevent track``
and ``siamevent demo`` work offline.
"""

from __future__ import annotations

import os
from pathlib import Path

from siamevent.errors import CheckpointError

WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"
WEIGHTS_FILE = "model.pt"


def shipped_weights_path(name: str) -> Path:
    """Path of the shipped checkpoint of preset ``name``; raise if it is not shipped."""
    path = WEIGHTS_DIR / name / WEIGHTS_FILE
    if not path.is_file():
        shipped = sorted(p.parent.name for p in WEIGHTS_DIR.glob(f"*/{WEIGHTS_FILE}"))
        raise CheckpointError(
            f"{path}: no shipped weights for {name!r} (shipped: {shipped or 'none yet'}); "
            "train a model with `siamevent train` and pass its checkpoint as --weights PATH "
            "(API: weights=PATH)"
        )
    return path


def load_pretrained(name: str = "fast", weights: str | os.PathLike | None = None):
    """``(SiamEventNet, ModelConfig)`` from ``weights`` or from the shipped checkpoint of ``name``."""
    from siamevent.models.checkpoint import load_network

    path = shipped_weights_path(name) if weights is None else Path(weights)
    return load_network(path)
