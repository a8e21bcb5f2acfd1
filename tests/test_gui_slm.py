"""The lab window on a rig file's SLM and DMD, and its SLM panel (pytest-qt, offscreen): the rows
show the rig's devices instead of "absent"; the scene's hologram is designed, shown on a
simulated SLM and on a Qt SLM window (on the GUI thread, asked for by the device thread), read
back and verified; a frame that does not read back as meant is a mismatch with its phase
difference. The GUI-thread caller runs a worker's calls on the GUI thread and gives up cleanly
when the GUI thread does not answer."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest

# Offscreen screens (tests/rig_helpers.OFFSCREEN_SCREENS), set before Qt is imported.
from rig_helpers import require_screens, use_offscreen_screens  # noqa: E402

_CONFIG = use_offscreen_screens()

pytest.importorskip("PySide6")
pytest.importorskip("pyqtgraph")
pytest.importorskip("pytestqt")

from PySide6.QtCore import QSettings  # noqa: E402

from angvel.gui.devices import ABSENT, CONNECTED, DISCONNECTED, FAILED  # noqa: E402
from angvel.gui.gui_thread import GuiThreadCaller, GuiThreadError  # noqa: E402
from angvel.gui.main_window import MainWindow  # noqa: E402
from angvel.gui.panels.slm import GENERATE, LOAD, SHOW, VERIFY  # noqa: E402
from angvel.gui.responsiveness import GapMeter  # noqa: E402
from angvel.gui.slm_hologram import READ_DRIVER, READ_SCREEN, verify  # noqa: E402
from angvel.instrument.acquire.rig import load_rig, rig_from_dict  # noqa: E402
from angvel.instrument.optics.hologram_png import write_hologram_png  # noqa: E402

RIGS = Path(__file__).resolve().parents[1] / "docs" / "rigs"
STEP_MS = 60_000


@pytest.fixture
def screens(qapp):
    return require_screens(("SLM",))


@pytest.fixture
def open_window(qtbot, tmp_path):
    """Factory: a shown MainWindow on a rig file (not the built-in bench); closed cleanly."""
    made: list[MainWindow] = []

    def make(rig) -> MainWindow:
        settings = QSettings(str(tmp_path / f"gui-{len(made)}.ini"), QSettings.Format.IniFormat)
        win = MainWindow(rig, virtual=False, settings=settings)
        win.show()
        made.append(win)
        qtbot.waitUntil(lambda: win.device_panel.state_of("SLM") != "" and win.device_panel.state_of("DMD") != "",
                        timeout=STEP_MS)
        return win

    yield make
    for win in made:
        if not win.closed:
            win.close()
            qtbot.waitUntil(lambda w=win: w.closed, timeout=STEP_MS)


def _connect(qtbot, win, name):
    win.connect_device(name)
    qtbot.waitUntil(lambda: win.device_panel.state_of(name) in (CONNECTED, FAILED), timeout=STEP_MS)
    assert win.device_panel.state_of(name) == CONNECTED, win.device_panel.error_of(name)


def _job(qtbot, panel, start, tag):
    with qtbot.waitSignal(panel.jobFinished, timeout=STEP_MS, check_params_cb=lambda t: t == tag):
        assert start()
    assert not panel.busy


def qt_slm_rig(settle_s=0.02):
    """A rig file's description with a Qt SLM on the offscreen screen "SLM", the virtual
    bench's DMD and a free-running simulated DAQ."""
    return rig_from_dict({
        "rig": {"name": "Qt SLM bench"},
        "daq": {"driver": "sim-serial", "options": {"paced": False}},
        "slm": {"kind": "qt", "model": "SDE1024", "screen": "SLM", "settle_s": settle_s},
        "dmd": {"kind": "simulated"},
        "analysis": {"model": "none"},
    })


def test_a_rig_files_slm_and_dmd_are_the_windows_rows_and_the_hologram_is_verified(qtbot, open_window, tmp_path):
    win = open_window(load_rig(RIGS / "virtual-bench.toml"))
    panel, slm = win.device_panel, win.slm_panel
    assert panel.state_of("SLM") == DISCONNECTED and panel.state_of("DMD") == DISCONNECTED  # not "absent"
    assert not slm.generate_button.isEnabled()  # nothing to design for before the SLM is connected
    _connect(qtbot, win, "SLM")
    _connect(qtbot, win, "DMD")
    assert "SDE1024" in panel.infos["SLM"].identity and "simulated" in panel.infos["SLM"].identity
    assert "0x0451" in panel.infos["DMD"].identity

    _job(qtbot, slm, slm.generate, GENERATE)
    assert slm.error == "" and slm.hologram is not None
    assert "scene 'paper'" in slm.source.text() and "l = ±4" in slm.source.text()
    assert "256 levels" in slm.lut.text() and "default calibration" in slm.lut.text()
    meter = GapMeter()
    meter.start()
    _job(qtbot, slm, slm.show_on_slm, SHOW)
    meter.stop()
    v = slm.verification
    assert v.match and v.max_phase_diff_rad == 0.0 and v.read_from == READ_DRIVER
    assert slm.result.text().startswith("✓ match") and "max phase difference 0.0000 rad" in slm.result.text()
    qtbot.waitUntil(lambda: "showing a hologram" in panel.infos["SLM"].detail, timeout=STEP_MS)

    # another hologram in the panel than on the SLM: a mismatch, with how far the phases differ
    other = slm.hologram.gray.copy()
    other[100:110, 200:210] = (other[100:110, 200:210].astype(np.int64) + 64) % 256
    path = write_hologram_png(other.astype(np.uint8), tmp_path / "other.png")
    _job(qtbot, slm, lambda: slm.load(path), LOAD)
    assert "file other.png" in slm.source.text() and "the file names no LUT" in slm.lut.text()
    _job(qtbot, slm, slm.verify_shown, VERIFY)
    v = slm.verification
    assert not v.match and v.differing == 100 and v.first == (100, 200)
    lut = slm.hologram.lut
    shown = win.devices.worker.handles["SLM"].device.frame
    expected = np.abs(lut.phase(other.astype(np.int64)) - lut.phase(shown.astype(np.int64))).max()
    assert v.max_phase_diff_rad == pytest.approx(min(expected, 2 * math.pi - expected))
    assert slm.result.text().startswith("✗ MISMATCH: 100 of 786432 pixels differ")
    print(f"\nSLM panel: {slm.result.text()}; event-loop gaps while showing: {meter.summary()}")
    assert meter.max_gap() < 0.2


def test_rows_absent_only_without_a_section(qtbot, open_window):
    lab = open_window(load_rig(RIGS / "paper-lab.toml"))  # a Qt SLM on HDMI-1, a LightCrafter on USB
    assert lab.device_panel.state_of("SLM") == DISCONNECTED and lab.device_panel.state_of("DMD") == DISCONNECTED
    lab.connect_device("SLM")
    lab.connect_device("DMD")
    qtbot.waitUntil(lambda: lab.device_panel.state_of("SLM") == FAILED and lab.device_panel.state_of("DMD") == FAILED,
                    timeout=STEP_MS)
    assert "HDMI-1" in lab.device_panel.error_of("SLM")  # this machine has no such screen: named
    print(f"\npaper lab rig here: SLM {lab.device_panel.error_of('SLM')!r}; DMD {lab.device_panel.error_of('DMD')!r}")
    assert "0x0451" in lab.device_panel.error_of("DMD")  # the LightCrafter's USB VID, looked for and not there
    serial = open_window(load_rig(RIGS / "serial-daq.toml"))  # a measurement rig: no [slm], no [dmd]
    assert serial.device_panel.state_of("SLM") == ABSENT and serial.device_panel.state_of("DMD") == ABSENT
    assert not serial.slm_panel.generate_button.isEnabled()


def test_a_qt_slm_is_shown_and_read_back_from_its_screen(qtbot, open_window, screens, monkeypatch):
    from angvel.drivers.display.qt import PixelExactDisplay

    win = open_window(qt_slm_rig())
    slm = win.slm_panel
    _connect(qtbot, win, "SLM")
    assert "qt screen 'SLM'" in win.device_panel.infos["SLM"].identity
    _job(qtbot, slm, slm.generate, GENERATE)
    meter = GapMeter()
    meter.start()
    _job(qtbot, slm, slm.show_on_slm, SHOW)
    meter.stop()
    v = slm.verification
    assert v.match and v.read_from == READ_SCREEN, slm.result.text()
    device = win.devices.worker.handles["SLM"].device
    assert np.array_equal(device.frame, slm.hologram.gray)
    gaps = meter.summary()

    # the screen shows one pixel three levels off: the driver refuses, the panel says by how much
    original = PixelExactDisplay.read_back

    def off_by_three(self):
        rgb = original(self)
        rgb[300, 400] = (rgb[300, 400].astype(np.int64) + 3) % 256
        return rgb

    monkeypatch.setattr(PixelExactDisplay, "read_back", off_by_three)
    _job(qtbot, slm, slm.show_on_slm, SHOW)
    v = slm.verification
    g = int(slm.hologram.gray[300, 400])
    lut = slm.hologram.lut
    step = abs(float(lut.phase(np.array([(g + 3) % 256]))[0] - lut.phase(np.array([g]))[0]))
    assert not v.match and v.differing == 1 and v.first == (300, 400) and v.max_level_diff == 3
    assert v.max_phase_diff_rad == pytest.approx(min(step, 2 * math.pi - step))
    assert "does not show the frame bit for bit" in v.note and "MISMATCH" in slm.result.text()
    print(f"\nQt SLM: show + read-back through the GUI thread, event-loop gaps {gaps}; tampered: {slm.result.text()}")
    assert gaps["max_ms"] < 200.0


def test_the_gui_thread_caller_runs_calls_there_and_gives_up_when_it_does_not_answer(qtbot):
    caller = GuiThreadCaller()
    gui = threading.current_thread()
    seen: list = []

    def ask(fn, timeout_s):
        try:
            seen.append(caller.call(fn, timeout_s=timeout_s))
        except Exception as exc:  # noqa: BLE001 (what the worker got is the test's subject)
            seen.append(exc)

    worker = threading.Thread(target=ask, args=(lambda: threading.current_thread(), 10.0))
    worker.start()
    qtbot.waitUntil(lambda: bool(seen), timeout=10_000)
    worker.join()
    assert seen.pop() is gui
    worker = threading.Thread(target=ask, args=(lambda: 1 / 0, 10.0))
    worker.start()
    qtbot.waitUntil(lambda: bool(seen), timeout=10_000)
    assert isinstance(seen.pop(), ZeroDivisionError)  # the call's own error, in the worker

    ran: list[int] = []
    worker = threading.Thread(target=ask, args=(lambda: ran.append(1), 0.2))
    worker.start()
    worker.join()  # the GUI thread does not run its event loop meanwhile: the worker gives up
    assert isinstance(seen.pop(), GuiThreadError)
    qtbot.wait(50)
    assert ran == []  # and the call it gave up on never runs later
    caller.close()
    with pytest.raises(GuiThreadError, match="closed"):
        caller.submit(time.monotonic)


def test_verify_through_the_lut_wraps_the_phase():
    from angvel.instrument.optics.lut import PhaseLUT

    lut = PhaseLUT.linear(2 * math.pi, 8)
    a = np.zeros((4, 4), np.uint8)
    b = a.copy()
    b[1, 2] = 250  # 250/255 of 2π from level 0: 0.15 rad the other way round
    v = verify(a, b, lut, READ_SCREEN)
    assert v.differing == 1 and v.first == (1, 2) and v.max_level_diff == 250
    assert v.max_phase_diff_rad == pytest.approx(2 * math.pi * 5 / 255)
    assert verify(a, a, lut, READ_SCREEN).match
    assert verify(a, np.zeros((2, 2), np.uint8), lut, READ_SCREEN).differing == 16
