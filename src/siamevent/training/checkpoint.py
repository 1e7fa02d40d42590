"""Checkpoints: a state dict plus its config as JSON, loaded with ``weights_only=True``.

Layout of the saved dict::

    format          "siamevent-checkpoint"
    version         1
    config          ExperimentConfig as a JSON string
    model           the SiamEventNet state dict
    optimizer       (resume checkpoints) the SGD state dict
    trainer         (resume checkpoints) {"epoch", "step", "global_step", "torch_rng", "cuda_rng"}
    checksum        SHA-256 of the model tensors (names, dtypes, shapes, bytes), verified on
                    load; checkpoints written before it existed have none and load as before

Only tensors, strings, numbers and containers are stored, so ``torch.load`` runs
with ``weights_only=True`` and never executes pickled code. Every failure to
read or match raises :class:`~siamevent.errors.CheckpointError` saying what is wrong.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch

from siamevent.errors import CheckpointError, ConfigError
from siamevent.io_utils import atomic_path
# the reading half lives beside the model, so the tracker loads networks without this layer
from siamevent.models.checkpoint import (FORMAT, VERSION, _listing, build_network, read_payload, stored_config,
                                         tensor_checksum)
from siamevent.training.config import ExperimentConfig, ModelConfig


def save_checkpoint(path: str | os.PathLike, model: torch.nn.Module, config: ExperimentConfig, *,
                    optimizer: torch.optim.Optimizer | None = None,
                    trainer_state: dict[str, Any] | None = None) -> Path:
    """Write a checkpoint atomically (temp file, then rename) and ``config.json`` beside it."""
    path = Path(path)
    model = getattr(model, "module", model)  # unwrap DistributedDataParallel
    payload: dict[str, Any] = {
        "format": FORMAT,
        "version": VERSION,
        "config": json.dumps(config.to_dict()),
        "model": {k: v.detach().cpu() for k, v in model.state_dict().items()},
    }
    non_finite = [k for k, v in payload["model"].items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if non_finite:
        raise CheckpointError(
            f"{path}: not written: the weights hold NaN or infinite values ({_listing(non_finite)}); "
            "the training diverged"
        )
    payload["checksum"] = tensor_checksum(payload["model"])
    if optimizer is not None:
        payload["optimizer"] = optimizer.state_dict()
    if trainer_state is not None:
        payload["trainer"] = trainer_state
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    config.save(path.parent / "config.json")
    return path


def read_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """The raw checkpoint dict, validated for format and config, its ``config`` an
    :class:`ExperimentConfig`; raises CheckpointError."""
    payload = read_payload(path, map_location)
    try:
        payload["config"] = ExperimentConfig.from_dict(stored_config(payload, path), where=f"{path}:config")
    except (ConfigError, TypeError) as exc:
        raise CheckpointError(f"{path}: the stored config is invalid: {exc}") from exc
    return payload


def load_model(path: str | os.PathLike, *, expected: ModelConfig | None = None,
               map_location: str | torch.device = "cpu"):
    """``(SiamEventNet, ExperimentConfig)`` from a checkpoint, in eval mode.

    With ``expected``, a checkpoint whose model config differs raises
    CheckpointError listing the differing fields.
    """
    payload = read_checkpoint(path, map_location)
    config: ExperimentConfig = payload["config"]
    return build_network(payload, config.model, path, expected=expected), config
