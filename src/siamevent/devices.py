"""Where the network runs: ``--device {auto,cpu,cuda}`` for track, evaluate and train."""

from __future__ import annotations

from siamevent.errors import ConfigError

DEVICE_CHOICES = ("auto", "cpu", "cuda")


def choose_device(preference: str = "auto", index: int = 0, flag: str = "--device"):
    """The ``torch.device`` for ``preference``: ``auto`` takes CUDA when a GPU is visible, else the CPU;
    ``cuda`` without one is a one-line error. ``index`` picks among several GPUs (modulo their count)."""
    import torch

    if preference not in DEVICE_CHOICES:
        raise ConfigError(f"{flag} must be one of {', '.join(DEVICE_CHOICES)}, got {preference!r}")
    if preference == "cpu" or (preference == "auto" and not torch.cuda.is_available()):
        return torch.device("cpu")
    if not torch.cuda.is_available():
        build = "this torch is a CPU-only build" if torch.version.cuda is None else "no CUDA GPU is visible"
        raise ConfigError(f"{flag} cuda asks for a GPU, but {build}; use {flag} auto or cpu "
                          "(or install a CUDA build of torch)")
    return torch.device("cuda", index % torch.cuda.device_count())
