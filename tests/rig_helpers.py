"""Helpers of the tests that run a rig file's commands (tests/test_one_rig.py,
tests/test_simulated_devices_rig.py) or open windows on offscreen screens
(tests/test_gui_wizard_rigs.py, tests/test_gui_slm.py, tests/test_display_qt.py)."""

from __future__ import annotations

import json
import subprocess
import time
from collections.abc import Sequence
from pathlib import Path

import pytest


#: Offscreen screens for the Qt tests: a desktop, the SLM (SDE1024, 1024 × 768), the
#: LightCrafter's video port (912 × 1140) and a high-DPI screen (devicePixelRatio 2).
OFFSCREEN_SCREENS = {"screens": [
    {"name": "Desktop", "x": 0, "y": 0, "width": 1280, "height": 800, "logicalDpi": 96, "logicalBaseDpi": 96, "dpr": 1},
    {"name": "SLM", "x": 1280, "y": 0, "width": 1024, "height": 768, "logicalDpi": 96, "logicalBaseDpi": 96, "dpr": 1},
    {"name": "DMD", "x": 2304, "y": 0, "width": 912, "height": 1140, "logicalDpi": 96, "logicalBaseDpi": 96, "dpr": 1},
    {"name": "HiDPI", "x": 3216, "y": 0, "width": 456, "height": 570, "logicalDpi": 96, "logicalBaseDpi": 96, "dpr": 2},
]}


def use_offscreen_screens() -> str:
    """Point Qt's offscreen platform at :data:`OFFSCREEN_SCREENS` (a config file in a fresh temp
    folder); call before Qt is imported. Returns the config file's path."""
    import os
    import tempfile

    path = os.path.join(tempfile.mkdtemp(prefix="angvel-qt-"), "screens.json")
    with open(path, "w") as fh:
        json.dump(OFFSCREEN_SCREENS, fh)
    os.environ["QT_QPA_PLATFORM"] = f"offscreen:configfile={path}"
    return path


def wait_for_running_daemon(proc: subprocess.Popen, status: Path, deadline_s: float, min_samples: int = 0) -> dict:
    """The daemon's status file once it says ``running`` with more than ``min_samples`` samples
    read (polled every 0.1 s for at most ``deadline_s`` s); fails the test if the daemon exits
    first or the deadline passes."""
    deadline = time.monotonic() + deadline_s
    st = None
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        try:
            st = json.loads(status.read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            st = None
        if st is not None and st["state"] == "running" and st["daq"]["samples"] > min_samples:
            return st
        time.sleep(0.1)
    pytest.fail(f"the daemon did not report running with > {min_samples} samples within {deadline_s:g} s: {st}")


def require_screens(names: Sequence[str]) -> list[str]:
    """The names of the running Qt application's screens; skips the test unless ``names`` are
    among them (another module started Qt with other screens first)."""
    from PySide6.QtGui import QGuiApplication

    have = [s.name() for s in QGuiApplication.screens()]
    if not set(names) <= set(have):
        pytest.skip(f"a Qt application with other screens ({have}) was started before this module")
    return have
