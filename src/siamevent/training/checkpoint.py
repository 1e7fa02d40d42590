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

import hashlib
import json
import os
import pickle
import zipfile
from pathlib import Path
from typing import Any

import torch

from siamevent.errors import CheckpointError, ConfigError
from siamevent.io_utils import atomic_path
from siamevent.training.config import ExperimentConfig, ModelConfig

FORMAT = "siamevent-checkpoint"
VERSION = 1
_SHOWN = 8


def tensor_checksum(state: dict[str, torch.Tensor]) -> str:
    """SHA-256 over a state dict's names, dtypes, shapes and bytes, in name order."""
    digest = hashlib.sha256()
    for name in sorted(state):
        tensor = state[name].detach().cpu().contiguous()
        digest.update(f"{name}|{tensor.dtype}|{tuple(tensor.shape)}|".encode())
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes() if tensor.numel() else b"")
    return digest.hexdigest()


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
    """The raw checkpoint dict, validated for format and config; raises CheckpointError."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint file not found")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except (RuntimeError, EOFError, OSError, ValueError, pickle.UnpicklingError, zipfile.BadZipFile) as exc:
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(
            f"{path}: cannot read checkpoint (corrupt or truncated file?): {first_line}"
        ) from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(
            f"{path}: not a siamevent checkpoint (no format={FORMAT!r} field); "
            "was it written by siamevent.training.checkpoint.save_checkpoint?"
        )
    if payload.get("version") != VERSION:
        raise CheckpointError(f"{path}: checkpoint version {payload.get('version')!r}, this siamevent reads {VERSION}")
    for key in ("config", "model"):
        if key not in payload:
            raise CheckpointError(f"{path}: checkpoint lacks its '{key}' entry (truncated or hand-edited?)")
    if "checksum" in payload and (
        not isinstance(payload["model"], dict) or tensor_checksum(payload["model"]) != payload["checksum"]
    ):
        raise CheckpointError(f"{path}: the weights do not match the checkpoint's checksum (corrupted file?)")
    try:
        payload["config"] = ExperimentConfig.from_dict(json.loads(payload["config"]), where=f"{path}:config")
    except (ConfigError, json.JSONDecodeError, TypeError) as exc:
        raise CheckpointError(f"{path}: the stored config is invalid: {exc}") from exc
    return payload


def _listing(names: list[str]) -> str:
    shown = ", ".join(names[:_SHOWN])
    return shown + (f" (+{len(names) - _SHOWN} more)" if len(names) > _SHOWN else "")


def check_state_dict(model: torch.nn.Module, state: dict[str, torch.Tensor], source: str) -> None:
    """Raise CheckpointError naming missing / unexpected keys and shape mismatches."""
    expected = model.state_dict()
    problems = []
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing:
        problems.append(f"missing keys: {_listing(missing)}")
    if unexpected:
        problems.append(f"unexpected keys: {_listing(unexpected)}")
    shapes = [
        f"{name} {tuple(state[name].shape)} vs model {tuple(tensor.shape)}"
        for name, tensor in expected.items()
        if name in state and tuple(state[name].shape) != tuple(tensor.shape)
    ]
    if shapes:
        problems.append(f"shape mismatches: {_listing(shapes)}")
    if problems:
        raise CheckpointError(f"{source}: state dict does not match the model: " + "; ".join(problems))


def config_differences(a: ModelConfig, b: ModelConfig) -> list[str]:
    da, db = a.to_dict(), b.to_dict()
    return [f"{k}: checkpoint {da[k]!r} vs expected {db[k]!r}" for k in da if da[k] != db[k]]


def load_model(path: str | os.PathLike, *, expected: ModelConfig | None = None,
               map_location: str | torch.device = "cpu"):
    """``(SiamEventNet, ExperimentConfig)`` from a checkpoint, in eval mode.

    With ``expected``, a checkpoint whose model config differs raises
    CheckpointError listing the differing fields.
    """
    from siamevent.models import SiamEventNet

    payload = read_checkpoint(path, map_location)
    config: ExperimentConfig = payload["config"]
    if expected is not None:
        differences = config_differences(config.model, expected)
        if differences:
            raise CheckpointError(f"{path}: model config does not match: " + "; ".join(differences))
    model = SiamEventNet(config.model)
    load_weights(model, payload["model"], str(path))
    return model.eval(), config


def load_weights(model: torch.nn.Module, state: dict[str, torch.Tensor], source: str) -> None:
    """Strict ``load_state_dict`` with a CheckpointError that names every mismatch."""
    model = getattr(model, "module", model)
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise CheckpointError(f"{source}: the 'model' entry is not a state dict of tensors")
    check_state_dict(model, state, source)
    model.load_state_dict(state)
