"""The installed package's identity: one version everywhere, and a clear line where OpenCV lacks contrib."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

import siamevent
from siamevent.baselines.opencv_trackers import create_opencv_tracker
from siamevent.cli import main
from siamevent.errors import TrackingError

REPO = Path(__file__).resolve().parents[1]


def test_version_is_a_release_number_and_the_cli_prints_it(capsys):
    assert re.fullmatch(r"\d+\.\d+\.\d+", siamevent.__version__)
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"siamevent {siamevent.__version__}"


def test_siamevent_version_command_runs_as_a_program():
    done = subprocess.run([sys.executable, "-m", "siamevent.cli", "--version"], capture_output=True, text=True,
                          timeout=60, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"siamevent {siamevent.__version__}"


def test_pyproject_takes_its_version_from_the_package_and_pins_no_torch():
    pyproject = (REPO / "pyproject.toml").read_text()
    assert 'dynamic = ["version"]' in pyproject
    assert 'version = { attr = "siamevent.__version__" }' in pyproject
    torch_requirement = re.search(r'"torch([^"]*)"', pyproject).group(1)
    assert "==" not in torch_requirement and torch_requirement.startswith(">=")


def test_changelog_has_an_entry_for_this_version():
    changelog = (REPO / "CHANGELOG.md").read_text()
    assert re.search(rf"^## .*\b{re.escape(siamevent.__version__)}\b", changelog, flags=re.MULTILINE)


def test_an_opencv_without_contrib_gives_one_line_naming_the_package(monkeypatch):
    import cv2

    monkeypatch.delattr(cv2, "TrackerCSRT_create", raising=False)
    monkeypatch.delattr(cv2, "legacy", raising=False)
    with pytest.raises(TrackingError) as error:
        create_opencv_tracker("csrt")
    message = str(error.value)
    assert "\n" not in message
    assert "contrib" in message and "pip install opencv-contrib-python-headless" in message
