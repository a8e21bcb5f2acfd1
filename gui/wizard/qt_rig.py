"""Validation rigs whose SLM or video port is a Qt window, for the wizard's device thread.

A ``qt`` SLM or a ``qt`` video port (``[display]``) is a full-screen window that must live on
the GUI thread, while the wizard runs :func:`angvel.instrument.validate.run.run_validation` on its
device thread; the validation rig :func:`angvel.drivers.compose.build_rig` opens
(``Rig.open_validation``) would open those windows on the thread that calls it, wait out the
SLM's settle time there and block it for each video. So for such rigs the wizard takes the
devices ``build_rig`` makes (closed) and puts the Qt ones behind the GUI thread
(:mod:`angvel.gui.gui_thread`):

- ``qt`` SLM with a simulated DMD: the virtual bench of the same rig with a simulated SLM
  (``Rig.open_validation``), with the Qt SLM as the bench's real screen
  (``VirtualBench.real_slm``: it shows every hologram the bench shows);
- a LightCrafter with its video port on a screen: a
  :class:`~angvel.drivers.bench.HardwareRig` of the Qt SLM (:func:`~angvel.gui.gui_thread.gui_thread_slm`;
  none for an external SLM), the rig's LightCrafter 4500 and ``[daq]`` driver, and the video
  port as a :class:`~angvel.gui.gui_thread.GuiThreadVideoPort` on ``display.screen`` (the
  rig's own Qt SLM and QtVideoPort objects are never opened).

:func:`simulated_video_rig` composes the same hardware rig from simulated devices — a Qt SLM
and a video port on two (offscreen) screens, the LightCrafter driver on the DLPC350 emulator's
pyusb backend and the bench DAQ — for the tests and ``benchmarks/bench_gui.py --wizard``: a
rig file cannot describe it yet. Its DAQ records the bench's dark detector, not the video on
the screen (the simulated devices behind these transports are not coupled physically), so its
correlations mean nothing; what it shows is that the wizard drives such a rig.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from typing import Any

from angvel.instrument.validate.rig import RigConfig

from angvel.gui.gui_thread import GuiThreadCaller, GuiThreadSlm, GuiThreadVideoPort, gui_thread_slm

log = logging.getLogger(__name__)


def has_qt_devices(config: RigConfig) -> bool:
    """True if the rig's SLM or the DMD's video port is a Qt window (``kind = "qt"``)."""
    return any(s is not None and s.kind == "qt" for s in (config.slm, config.display))


def _close_all(parts: list[Any]) -> None:
    for dev in reversed(parts):
        if dev is None:
            continue
        try:
            dev.close()
        except Exception as exc:  # closing after a failure: say so, go on closing the others
            log.warning("closing %r after a failed open: %s", dev, exc)


def open_hardware_rig(slm: Any, dmd: Any, port: Any, daq: Any) -> Any:
    """A :class:`~angvel.drivers.bench.HardwareRig` of these devices, opened; if one of them
    fails to open, those already open are closed and the error is raised."""
    from angvel.drivers.bench import HardwareRig

    try:
        return HardwareRig(slm, dmd, port, daq)
    except BaseException:
        _close_all([slm, dmd, port, daq])
        raise


def compose_qt_rig(config: RigConfig, caller: GuiThreadCaller) -> Any:
    """The validation rig of ``config`` with its Qt devices on the GUI thread (module
    docstring), its devices open. Call it from a worker thread. Raises RigConfigError for a
    rig that cannot validate, the devices' errors when one cannot be opened (those opened are
    closed again)."""
    from angvel.drivers.compose import build_rig

    config.require_validation()
    assert config.slm is not None and config.display is not None  # required above
    if config.is_virtual:
        bench = build_rig(replace(config, slm=replace(config.slm, kind="simulated"))).open_validation()
        try:
            screen = gui_thread_slm(config, caller)
            screen.open()
        except BaseException:
            bench.close()
            raise
        bench.real_slm = screen
        return bench
    parts = build_rig(config)  # closed devices; its Qt SLM and video port are never opened
    slm = gui_thread_slm(config, caller) if config.slm.kind == "qt" else None
    return open_hardware_rig(slm, parts.dmd, GuiThreadVideoPort(caller, config.display.screen), parts.daq)


def simulated_video_rig(caller: GuiThreadCaller, slm_screen: str | int = "SLM", dmd_screen: str | int = "DMD",
                        *, seed: int = 0, settle_s: float = 0.0) -> Any:
    """A Qt-SLM + video-display rig of simulated devices (module docstring), open: the
    SDE1024 as a Qt window on ``slm_screen`` (1024 × 768 px), the video port on ``dmd_screen``
    (912 × 1140 px), the LightCrafter 4500 driver on the DLPC350 emulator's pyusb backend, and
    the bench DAQ paced to the wall clock (noise ``seed``). Call it from a worker thread."""
    from angvel.drivers.daq import create_driver
    from angvel.drivers.dmd.emulator_usb import SimulatedDlpc350Backend
    from angvel.drivers.dmd.lightcrafter import LightCrafter4500
    from angvel.drivers.slm.qt_slm import QtSLM
    from angvel.instrument.optics.slm_models import slm_model

    panel = QtSLM(slm_model("SDE1024"), slm_screen, serial="SIM-QT-SLM", settle_s=0.0, verify=False)
    slm = GuiThreadSlm(caller, panel, settle_s, label=f"the SDE1024 on screen {slm_screen!r}")
    dmd = LightCrafter4500(backend=SimulatedDlpc350Backend())
    port = GuiThreadVideoPort(caller, dmd_screen)
    daq = create_driver("bench", seed=seed, imperfections="default", paced=True)
    return open_hardware_rig(slm, dmd, port, daq)


def simulated_video_config(name: str = "simulated Qt rig", range_v: float = 1.0) -> RigConfig:
    """The rig description that goes with :func:`simulated_video_rig` (for the wizard's
    pages: its name, not virtual, the DAQ's range ±``range_v`` V)."""
    from angvel.instrument.acquire.rig import DaqSection, DisplaySection, DmdSection, SlmSection

    return RigConfig(
        name=name,
        description="Qt SLM and video port on screens; LightCrafter driver on the DLPC350 emulator; bench DAQ",
        daq=DaqSection(driver="bench", range_v=range_v),
        slm=SlmSection("qt", "SDE1024", "SLM", "SIM-QT-SLM", 0.0),
        dmd=DmdSection("lightcrafter"),
        display=DisplaySection("qt", "DMD"),
    )
