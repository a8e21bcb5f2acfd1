"""``angvel gui``: the QApplication, the main window, and the screenshot modes.

- no option / ``--bench virtual``: the virtual bench (simulated SLM, emulated DMD, simulated
  serial DAQ streaming the paper scene's flow, seeded by ``--seed``);
- ``--rig RIG.toml``: a rig file (the one format of :mod:`angvel.instrument.acquire.rig`; the
  validation wizard uses it too when it has ``[slm]``, ``[dmd]`` and ``[display]``); an error in
  it is shown in a message box (and on stderr), never as a traceback, and the command exits
  with status 2;
- ``--screenshot FILE --after S``: start acquiring, after S seconds save a PNG of the main
  window, close it (the run stops cleanly) and exit 0;
- ``--slm-screenshot FILE`` (with or without ``--screenshot``): meanwhile the SLM panel designs
  the scene's hologram, shows it on the SLM and reads it back; once both that and the S seconds
  are done, a PNG of the SLM tab (the dock with its tab bar) is saved;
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

#: Longest wait for the SLM panel's Generate and Show after the window's shot (s).
SLM_DEADLINE_S = 60.0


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
    shot = getattr(args, "screenshot", None)
    slm_shot = getattr(args, "slm_screenshot", None)
    shooting = shot is not None or slm_shot is not None
    headless = shooting or getattr(args, "wizard_screenshots", None) is not None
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
        if not shooting:
            from PySide6.QtWidgets import QMessageBox

            QMessageBox.critical(None, "angvel — rig file", f"The rig file cannot be used:\n\n{exc}")
        return 2

    from angvel.gui.main_window import MainWindow

    settings = None
    if shooting:
        # a screenshot shows the defaults, whatever the user last chose, and leaves the
        # user's settings alone
        from PySide6.QtCore import QSettings

        tmp = tempfile.TemporaryDirectory(prefix="angvel-gui-")
        settings = QSettings(str(Path(tmp.name) / "settings.ini"), QSettings.Format.IniFormat)
    win = MainWindow(rig, virtual=virtual, settings=settings, restore_geometry=not shooting)
    win.show()
    if shooting:
        win.resize(1600, 1000)  # the same size whatever the user's last window was
        return _screenshot(app, win, None if shot is None else Path(shot), float(args.after),
                           None if slm_shot is None else Path(slm_shot))
    app.exec()
    return 0


def _save(pixmap, path: Path) -> bool:
    """Save ``pixmap`` as the PNG ``path`` (its folder made); False (and a message) if not."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if not pixmap.save(str(path)):
        print(f"angvel gui: could not save the screenshot {path}", file=sys.stderr)
        return False
    print(f"angvel gui: saved {path}")
    return True


def slm_tab_rect(win):
    """The SLM dock and the tab bar it shares with the statistics, in ``win``'s coordinates
    (a QRect for ``win.grab``)."""
    from PySide6.QtCore import QPoint, QRect
    from PySide6.QtWidgets import QTabBar

    dock = win.docks["SLM"]
    rect = QRect(dock.mapTo(win, QPoint(0, 0)), dock.size())
    for bar in win.findChildren(QTabBar):
        if bar.isVisible() and any(bar.tabText(i) == "SLM" for i in range(bar.count())):
            rect = rect.united(QRect(bar.mapTo(win, QPoint(0, 0)), bar.size()))
    return rect


def _screenshot(app, win, path: Path | None, after_s: float, slm_path: Path | None = None) -> int:
    """Start a run; after ``after_s`` seconds of acquisition save the window as ``path``; with
    ``slm_path`` the SLM panel meanwhile generates the scene's hologram, shows it on the SLM and
    reads it back, and the SLM tab is saved as ``slm_path`` once that is done too (at most
    :data:`SLM_DEADLINE_S` after the window's shot). Then close and return the exit status:
    0, or 1 if the run did not start, the SLM chain failed or a file was not saved (the shots
    are still taken, showing the error)."""
    from PySide6.QtCore import QTimer

    from angvel.gui.devices import ABSENT, CONNECTED, FAILED
    from angvel.gui.panels.slm import GENERATE, SHOW

    result = {"code": 0}
    panel = win.slm_panel
    # SLM chain: "connect" → "generate" → "show" → "done"; "due" once the S seconds are over
    slm = {"stage": "done" if slm_path is None else "connect", "due": False, "taken": False}

    def finish() -> None:
        win.close()

    def grab_slm() -> None:
        win.render()
        if not _save(win.grab(slm_tab_rect(win)), slm_path):
            result["code"] = 1
        finish()

    def shoot_slm() -> None:
        if slm["taken"]:
            return
        slm["taken"] = True
        win.docks["SLM"].raise_()
        QTimer.singleShot(300, grab_slm)  # laid out and painted first

    def slm_failed(msg: str) -> None:
        if slm["stage"] == "done":
            return
        print(f"angvel gui: SLM panel: {msg}", file=sys.stderr)
        result["code"] = 1
        slm["stage"] = "done"
        if slm["due"]:
            shoot_slm()

    def on_slm_info(info) -> None:
        if info.name != "SLM" or slm["stage"] != "connect":
            return
        if info.state == CONNECTED:
            slm["stage"] = "generate"
            if not panel.generate():
                slm_failed("could not submit Generate")
        elif info.state in (FAILED, ABSENT):
            slm_failed(f"the SLM is {info.state}: {info.error or info.identity}")

    def on_job(tag: str) -> None:
        if tag == GENERATE and slm["stage"] == "generate":
            if panel.hologram is None:
                slm_failed(f"Generate failed: {panel.error}")
                return
            slm["stage"] = "show"
            if not panel.show_on_slm():
                slm_failed("could not submit Show on SLM")
        elif tag == SHOW and slm["stage"] == "show":
            if panel.verification is None:
                slm_failed(f"Show on SLM failed: {panel.error}")
                return
            print(f"angvel gui: SLM panel: {panel.result.text()}")
            slm["stage"] = "done"
            if slm["due"]:
                shoot_slm()

    def shoot() -> None:
        win.render()
        if path is not None and not _save(win.grab(), path):
            result["code"] = 1
        if slm_path is None:
            finish()
            return
        slm["due"] = True
        if slm["stage"] == "done":
            shoot_slm()
        else:
            QTimer.singleShot(int(SLM_DEADLINE_S * 1000),
                              lambda: slm_failed(f"not done after {SLM_DEADLINE_S:g} s (stage {slm['stage']})"))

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
    if slm_path is not None:
        win.devices.info.connect(on_slm_info)  # after the panel's own slot: it knows the state first
        panel.jobFinished.connect(on_job)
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
