"""Reading a network from a checkpoint: the model layer's half of the checkpoint format.

``siamevent.training.checkpoint`` writes checkpoints (and reads their whole experiment
config back for resuming). Loading a network needs only the model config stored in it,
so the tracker and the baselines load through here and import nothing from training.
The layout is documented in :mod:`siamevent.training.checkpoint`.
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
from siamevent.models.config import ModelConfig

FORMAT = "siamevent-checkpoint"
VERSION = 1
ZIP_MAGIC = b"PK\x03\x04"
_SHOWN = 8


def tensor_checksum(state: dict[str, torch.Tensor]) -> str:
    """SHA-256 over a state dict's names, dtypes, shapes and bytes, in name order."""
    digest = hashlib.sha256()
    for name in sorted(state):
        tensor = state[name].detach().cpu().contiguous()
        digest.update(f"{name}|{tensor.dtype}|{tuple(tensor.shape)}|".encode())
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes() if tensor.numel() else b"")
    return digest.hexdigest()


def read_payload(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """The raw checkpoint dict, validated for format, version and checksum, its ``config``
    still the stored JSON string; raises CheckpointError."""
    path = Path(path)
    if path.is_dir():
        if (path / "search.onnx").is_file():
            raise CheckpointError(f"{path}: a folder of ONNX graphs written by `siamevent export-onnx`, not a "
                                  "checkpoint; track with it through --backend onnx (API: backend='onnx')")
        raise CheckpointError(f"{path}: is a folder, not a checkpoint file; pass the .pt file in it "
                              "(a training run writes model.pt, best.pt and last.pt)")
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint file not found")
    with open(path, "rb") as handle:
        start = handle.read(4)
    if start != ZIP_MAGIC:
        # torch.save writes a zip archive; torch.load's own error for anything else is
        # a paragraph about weights_only that says nothing of the file
        shown = f"it starts with {start!r}" if start else "it is empty"
        raise CheckpointError(f"{path}: not a PyTorch checkpoint ({shown}; torch.save writes a zip archive)")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except (RuntimeError, EOFError, OSError, ValueError, pickle.UnpicklingError, zipfile.BadZipFile) as exc:
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        # torch follows its one-line cause with advice in further sentences on the same line
        first_line = first_line.split(". ")[0]
        if first_line.startswith("Weights only load failed"):
            first_line = "it holds Python objects besides tensors, which a weights-only load refuses"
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
    return payload


def stored_config(payload: dict[str, Any], path) -> dict[str, Any]:
    """The checkpoint's experiment config as a dict (parsed JSON); raises CheckpointError."""
    try:
        config = json.loads(payload["config"])
    except (json.JSONDecodeError, TypeError) as exc:
        raise CheckpointError(f"{path}: the stored config is invalid: {exc}") from exc
    if not isinstance(config, dict):
        raise CheckpointError(f"{path}: the stored config is invalid: not a JSON object")
    return config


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


def load_weights(model: torch.nn.Module, state: dict[str, torch.Tensor], source: str) -> None:
    """Strict ``load_state_dict`` with a CheckpointError that names every mismatch."""
    model = getattr(model, "module", model)
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise CheckpointError(f"{source}: the 'model' entry is not a state dict of tensors")
    check_state_dict(model, state, source)
    model.load_state_dict(state)


def build_network(payload: dict[str, Any], model_config: ModelConfig, path, *, expected: ModelConfig | None = None):
    """A ``SiamEventNet`` of ``model_config`` holding the payload's weights, in eval mode."""
    from siamevent.models.siamese import SiamEventNet

    if expected is not None:
        differences = config_differences(model_config, expected)
        if differences:
            raise CheckpointError(f"{path}: model config does not match: " + "; ".join(differences))
    model = SiamEventNet(model_config)
    load_weights(model, payload["model"], str(path))
    return model.eval()


def load_network(path: str | os.PathLike, *, expected: ModelConfig | None = None,
                 map_location: str | torch.device = "cpu"):
    """``(SiamEventNet, ModelConfig)`` from a checkpoint, in eval mode; only the stored model
    config is read. With ``expected``, a differing model config raises CheckpointError."""
    payload = read_payload(path, map_location)
    stored = stored_config(payload, path)
    try:
        model_config = ModelConfig.from_dict(stored.get("model", {}), where=f"{path}:config.model")
    except (ConfigError, TypeError) as exc:
        raise CheckpointError(f"{path}: the stored config is invalid: {exc}") from exc
    return build_network(payload, model_config, path, expected=expected), model_config
