"""Shared fixtures. Real data lives in ../shared/data (or $SIAMEVENT_DATA); never in the repo."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


def _shared_data_dir() -> Path:
    env = os.environ.get("SIAMEVENT_DATA")
    return Path(env) if env else REPO_ROOT.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The real recordings and videos; skips only where ../shared is absent (it is present in CI)."""
    path = _shared_data_dir()
    if not path.is_dir():
        pytest.skip(f"real data not found at {path}: set SIAMEVENT_DATA or place ../shared beside the repo")
    return path
