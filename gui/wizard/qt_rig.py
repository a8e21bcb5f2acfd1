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

A rig of simulated devices behind their real transports (``dmd.transport = "emulated"``,
docs/rigs/simulated-devices.toml) is such a hardware rig: its GUI-thread SLM and video port
are given the composed rig's screen sinks (``Rig.screen_sink``), so the simulated panel and
the emulated DLPC350 read what those windows show, and the rig's DAQ measures the light they
make (:mod:`angvel.drivers.bench.coupled`).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from angvel.instrument.validate.rig import RigConfig

from angvel.gui.gui_thread import GuiThreadCaller, GuiThreadVideoPort, gui_thread_slm


def has_qt_devices(config: RigConfig) -> bool:
    """True if the rig's SLM or the DMD's video port is a Qt window (``kind = "qt"``)."""
    return any(s is not None and s.kind == "qt" for s in (config.slm, config.display))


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
    slm = gui_thread_slm(config, caller, parts.screen_sink("slm")) if config.slm.kind == "qt" else None
    port = GuiThreadVideoPort(caller, config.display.screen, sink=parts.screen_sink("display"))
    try:
        return parts.open_validation(slm=slm, display=port)
    except BaseException:
        parts.close()
        raise
