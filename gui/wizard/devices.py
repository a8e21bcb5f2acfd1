"""Connecting the wizard's rig (on its device thread): the rig is built, its devices' identities
become the lines of the setup page; a rig that cannot be built has its devices probed one by one
so that an absent one is named. Only :func:`angvel.drivers.compose.build_rig` (the validation
rig, a probed DMD or DAQ), the drivers' own open/close and, for
rigs with Qt windows, :func:`angvel.gui.wizard.qt_rig.compose_qt_rig` are used.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from angvel.instrument.errors import AngvelError
from angvel.instrument.validate.rig import RigConfig, check_validation_rig

from angvel.gui.wizard.qt_rig import compose_qt_rig, has_qt_devices


@dataclass(frozen=True)
class DeviceLine:
    """One device as the setup page shows it: ``role`` (SLM, DMD, DAQ), ``identity`` text
    and ``error`` ("" when the device answered)."""

    role: str
    identity: str
    error: str = ""

    @property
    def ok(self) -> bool:
        """True if the device was found and opened."""
        return not self.error


@dataclass(frozen=True, eq=False)
class Connection:
    """The outcome of connecting: the rig (None if it could not be built or may not be run
    here), one line per device, and ``message`` saying why the rig cannot run ("" if it can)."""

    rig: Any
    devices: tuple[DeviceLine, ...]
    message: str = ""

    @property
    def runnable(self) -> bool:
        """True when validation runs can be made on :attr:`rig`."""
        return self.rig is not None and not self.message


def rig_runnable(config: RigConfig, gui_thread: bool = False) -> str:
    """Why ``config`` cannot be run from a worker thread ("" if it can).

    A ``qt`` SLM or video port is a Qt window: it must be created and painted on the GUI
    thread, and :class:`angvel.drivers.bench.HardwareRig` plays the video by blocking its caller
    for the whole video. With ``gui_thread`` (a :class:`~angvel.gui.gui_thread.GuiThreadCaller`
    is at hand) the wizard puts those windows on the GUI thread and plays the video from its
    event loop (:mod:`angvel.gui.wizard.qt_rig`); without one such a rig is refused with this
    message.
    """
    qt = [t for t, d in (("slm", config.slm), ("display", config.display)) if d is not None and d.kind == "qt"]
    if not qt or gui_thread:
        return ""
    return (
        f"{' and '.join(f'{t}.kind = qt' for t in qt)}: these devices are Qt windows that play on the "
        "thread that calls them and block it for the whole video; without the GUI thread's caller "
        "they cannot run here. Use `angvel validate --rig RIG.toml` for this rig."
    )


def _bench_devices(bench: Any) -> tuple[DeviceLine, ...]:
    """Identities of the virtual bench's devices. Only what the drivers already know is read:
    a USB command to the DMD would advance the bench clock and change the noise the runs see,
    so the numbers would no longer equal ``angvel validate``'s."""
    slm = bench.slm.identity()
    panel = bench.panel
    dmd = bench.dmd
    c = dmd.constraints
    screen = "" if bench.real_slm is None else f"; shown on {bench.real_slm!r} too"
    return (
        DeviceLine("SLM", f"{slm.vendor} {slm.model} s/n {slm.serial} ({slm.driver}; "
                          f"{panel.width} × {panel.height} px, {panel.bit_depth}-bit){screen}"),
        DeviceLine("DMD", f"LightCrafter 4500 on the simulated DLPC350, {dmd.transport.description}; "
                          f"{c.columns} × {c.rows} mirrors, {c.video_rate_hz:g} Hz video port; {dmd.state.value}"),
        DeviceLine("DAQ", f"{bench.daq.identity}"),
    )


def _rig_devices(rig: Any) -> tuple[DeviceLine, ...]:
    """Identities of a hardware rig's devices (read from the open devices)."""
    slm = rig.slm
    if slm is None:
        slm_line = DeviceLine("SLM", "external SLM (not driven by angvel)")
    else:
        slm_line = _probe("SLM", lambda: _slm_text(slm.identity(), slm.constraints, repr(slm)))
    dmd = rig.dmd

    def dmd_text() -> str:
        c = dmd.constraints
        return f"{dmd.identity()}; {c.columns} × {c.rows} mirrors; {rig.port!r}; {dmd.state.value}"

    return (slm_line, _probe("DMD", dmd_text), _probe("DAQ", lambda: str(rig.daq.identity)))


def _slm_text(ident: Any, panel: Any, where: str) -> str:
    return (f"{ident.vendor} {ident.model} s/n {ident.serial or '—'} ({ident.driver}; "
            f"{panel.width} × {panel.height} px, {panel.bit_depth}-bit); {where}")


def _probe(role: str, open_and_describe: Callable[[], str]) -> DeviceLine:
    try:
        return DeviceLine(role, open_and_describe())
    except AngvelError as exc:
        return DeviceLine(role, "", str(exc))
    except Exception as exc:  # a driver's own failure (e.g. pyusb): shown, never raised
        return DeviceLine(role, "", f"{type(exc).__name__}: {exc}")


def _probe_hardware(config: RigConfig) -> tuple[DeviceLine, ...]:
    """Open and close each real device once to show who answers."""
    from angvel.drivers.compose import build_rig

    def dmd() -> str:
        dev = build_rig(config).dmd
        dev.open()
        try:
            return f"{dev.identity()}; {dev.state.value}"
        finally:
            dev.close()

    def daq() -> str:
        drv = build_rig(config).daq
        drv.open()
        try:
            return str(drv.identity)
        finally:
            drv.close()

    slm = config.slm
    assert slm is not None  # a rig the wizard probes has passed check_validation_rig
    slm_line = DeviceLine(
        "SLM",
        {"qt": f"{slm.model} on screen {slm.screen!r} (a Qt window)",
         "external": "external SLM (not driven by angvel)"}.get(slm.kind, slm.kind),
    )
    return (slm_line, _probe("DMD", dmd), _probe("DAQ", daq))


def connect_rig(config: RigConfig, caller: Any = None) -> Connection:
    """Build the rig of ``config`` and describe its devices (worker thread).

    A rig with Qt windows (a rig of simulated devices behind their real transports too) is
    composed by :func:`angvel.gui.wizard.qt_rig.compose_qt_rig` with ``caller`` (a
    :class:`~angvel.gui.gui_thread.GuiThreadCaller`), any other by
    :func:`angvel.drivers.compose.build_rig`. A rig that cannot be built or run
    (:func:`rig_runnable`) has its devices probed one by one so an absent one is named.
    Never raises for a missing device: the errors are in the returned lines.
    """
    from angvel.drivers.compose import build_rig

    try:
        check_validation_rig(config)
    except AngvelError as exc:
        return Connection(None, (), str(exc))
    if caller is not None and has_qt_devices(config):
        try:
            rig = compose_qt_rig(config, caller)
        except Exception as exc:  # a driver's own failure too: shown, never raised
            text = str(exc) if isinstance(exc, AngvelError) else f"{type(exc).__name__}: {exc}"
            devices = _probe_hardware(config) if not config.is_virtual else ()
            return Connection(None, devices, f"the rig could not be built: {text}")
        from angvel.drivers.bench import VirtualBench

        lines = _bench_devices(rig) if isinstance(rig, VirtualBench) else _rig_devices(rig)
        return Connection(rig, lines)
    why = rig_runnable(config, caller is not None)
    if why:
        devices = _probe_hardware(config) if not config.is_virtual else ()
        return Connection(None, devices, why)
    try:
        rig = build_rig(config).open_validation()
    except AngvelError as exc:
        return Connection(None, (), f"the rig could not be built: {exc}")
    return Connection(rig, _bench_devices(rig))
