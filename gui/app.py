"""``angvel gui``: the QApplication, the main window, and the screenshot modes.

- no option / ``--bench virtual``: the virtual bench (simulated SLM, emulated DMD, simulated
  serial DAQ streaming the paper scene's flow, seeded by ``--seed``);
- ``--rig RIG.toml``: a rig file (the one format of :mod:`angvel.instrument.acquire.rig`; the
  validation wizard uses it too when it has ``[slm]``, ``[dmd]`` and ``[display]``); an error in
  it is shown in a message box (and on stderr), never as a traceback, and the command exits
  with status 2;
- ``--screenshot FILE --after S``: start acquiring, after S seconds save a PNG of the main
  window, close it (the run stops cleanly) and exit 0;
- ``--wizard-screenshots DIR``: :func:`angvel.gui.wizard.save_wizard_screenshots` saves one PNG per
  wizard page; exit 0.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import tempfile
from pathlib import Path

from angvel.instrument.errors import AngvelError

log = logging.getLogger(__name__)


def _app():
    from PySide6.QtWidgets import QApplication

    app = QApplication.instance()
    if app is None:
        app = QApplication(sys.argv[:1])
        app.setOrganizationName("angvel")
        app.setApplicationName("angvel-gui")
    return app


def _rig(args: argparse.Namespace):
    """The rig to run; raises RigConfigError for a bad rig file."""
    from angvel.instrument.acquire.rig import load_rig, virtual_bench

    if getattr(args, "rig", None) is not None:
        return load_rig(args.rig), False
    return virtual_bench(seed=int(getattr(args, "seed", 0))), True


def run_gui(args: argparse.Namespace) -> int:
    """Run the GUI as ``args`` says (see the module docstring); returns the exit status."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    headless = getattr(args, "screenshot", None) is not None or getattr(args, "wizard_screenshots", None) is not None
    if headless and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        # the screenshot modes draw the same window without a screen (docs, CI)
        os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    app = _app()
    if getattr(args, "wizard_screenshots", None) is not None:
        return _wizard_screenshots(Path(args.wizard_screenshots), int(getattr(args, "seed", 0)))
    try:
        rig, virtual = _rig(args)
    except AngvelError as exc:
        print(f"angvel gui: {exc}", file=sys.stderr)
        if getattr(args, "screenshot", None) is None:
            from PySide6.QtWidgets import QMessageBox

            QMessageBox.critical(None, "angvel — rig file", f"The rig file cannot be used:\n\n{exc}")
        return 2

    from angvel.gui.main_window import MainWindow

    shot = getattr(args, "screenshot", None)
    settings = None
    if shot is not None:
        # a screenshot shows the defaults, whatever the user last chose, and leaves the
        # user's settings alone
        from PySide6.QtCore import QSettings

        tmp = tempfile.TemporaryDirectory(prefix="angvel-gui-")
        settings = QSettings(str(Path(tmp.name) / "settings.ini"), QSettings.Format.IniFormat)
    win = MainWindow(rig, virtual=virtual, settings=settings, restore_geometry=shot is None)
    win.show()
    if shot is not None:
        win.resize(1600, 1000)  # the same size whatever the user's last window was
        return _screenshot(app, win, Path(shot), float(args.after))
    app.exec()
    return 0


def _screenshot(app, win, path: Path, after_s: float) -> int:
    """Start a run, wait ``after_s`` seconds of acquisition, save the window, close, exit 0."""
    from PySide6.QtCore import QTimer

    result = {"code": 0}

    def shoot() -> None:
        win.render()
        path.parent.mkdir(parents=True, exist_ok=True)
        if not win.grab().save(str(path)):
            print(f"angvel gui: could not save the screenshot {path}", file=sys.stderr)
            result["code"] = 1
        else:
            print(f"angvel gui: saved {path}")
        win.close()

    def on_state(state: str) -> None:
        if state == "running" and not getattr(on_state, "armed", False):
            on_state.armed = True  # type: ignore[attr-defined]
            QTimer.singleShot(int(after_s * 1000), shoot)

    def on_fail(msg: str) -> None:
        print(f"angvel gui: could not start: {msg}", file=sys.stderr)
        result["code"] = 1
        QTimer.singleShot(500, shoot)

    # the window's own signals, emitted in the GUI thread once the window has taken the
    # engine's news into account
    win.runStateChanged.connect(on_state)
    win.startFailed.connect(on_fail)
    win.connect_device("SLM")
    win.connect_device("DMD")
    QTimer.singleShot(0, win.start)
    app.exec()
    return result["code"]


def _wizard_screenshots(directory: Path, seed: int) -> int:
    try:
        from angvel.gui.wizard import save_wizard_screenshots
    except ImportError as exc:
        print(f"angvel gui: the validation wizard is not available: {exc}", file=sys.stderr)
        return 1
    try:
        paths = save_wizard_screenshots(directory, seed=seed)
    except AngvelError as exc:
        print(f"angvel gui: {exc}", file=sys.stderr)
        return 1
    for p in paths:
        print(f"angvel gui: saved {p}")
    return 0
