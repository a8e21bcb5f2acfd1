"""Connecting the wizard's rig (on its device thread): the virtual bench is built, a rig the
wizard cannot drive is probed device by device; each device's identity or error is a line of
the setup page. Only :func:`angvel.drivers.bench.build_rig` (the validation rig),
:func:`angvel.drivers.bench.build_daq` (a probed DAQ) and the drivers' own open/close are used.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from angvel.instrument.errors import AngvelError
from angvel.instrument.validate.rig import RigConfig, check_validation_rig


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


def rig_runnable(config: RigConfig) -> str:
    """Why ``config`` cannot be run from a worker thread ("" if it can).

    A ``qt`` SLM or video port is a Qt window: it must be created and painted on the GUI
    thread, and :class:`angvel.drivers.bench.HardwareRig` plays the video by blocking its caller
    for the whole video. Running it from the wizard would either touch widgets from a worker
    thread or freeze the window, so the wizard refuses with this message instead.
    """
    qt = [t for t, d in (("slm", config.slm), ("display", config.display)) if d is not None and d.kind == "qt"]
    if not qt:
        return ""
    return (
        f"{' and '.join(f'{t}.kind = qt' for t in qt)}: these devices are Qt windows that play on the "
        "thread that calls them and block it for the whole video; the wizard keeps the window "
        "responsive and cannot run them yet. Use `angvel validate --rig RIG.toml` for this rig."
    )


def _bench_devices(bench: Any) -> tuple[DeviceLine, ...]:
    """Identities of the virtual bench's devices. Only what the drivers already know is read:
    a USB command to the DMD would advance the bench clock and change the noise the runs see,
    so the numbers would no longer equal ``angvel validate``'s."""
    slm = bench.slm.identity()
    panel = bench.panel
    dmd = bench.dmd
    c = dmd.constraints
    return (
        DeviceLine("SLM", f"{slm.vendor} {slm.model} s/n {slm.serial} ({slm.driver}; "
                          f"{panel.width} × {panel.height} px, {panel.bit_depth}-bit)"),
        DeviceLine("DMD", f"LightCrafter 4500 on the simulated DLPC350, {dmd.transport.description}; "
                          f"{c.columns} × {c.rows} mirrors, {c.video_rate_hz:g} Hz video port; {dmd.state.value}"),
        DeviceLine("DAQ", f"{bench.daq.identity}"),
    )


def _probe(role: str, open_and_describe: Callable[[], str]) -> DeviceLine:
    try:
        return DeviceLine(role, open_and_describe())
    except AngvelError as exc:
        return DeviceLine(role, "", str(exc))
    except Exception as exc:  # a driver's own failure (e.g. pyusb): shown, never raised
        return DeviceLine(role, "", f"{type(exc).__name__}: {exc}")


def _probe_hardware(config: RigConfig) -> tuple[DeviceLine, ...]:
    """Open and close each real device once to show who answers."""
    from angvel.drivers.bench import build_daq
    from angvel.drivers.dmd.lightcrafter import LightCrafter4500

    def dmd() -> str:
        dev = LightCrafter4500()
        dev.open()
        try:
            return f"{dev.identity()}; {dev.state.value}"
        finally:
            dev.close()

    def daq() -> str:
        drv = build_daq(config)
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


def connect_rig(config: RigConfig) -> Connection:
    """Build the rig of ``config`` and describe its devices (worker thread).

    The virtual bench is built (:func:`angvel.drivers.bench.build_rig`); a rig that the wizard cannot
    run (:func:`rig_runnable`) has its devices probed one by one so an absent one is named.
    Never raises for a missing device: the errors are in the returned lines.
    """
    from angvel.drivers.bench import build_rig

    try:
        check_validation_rig(config)
    except AngvelError as exc:
        return Connection(None, (), str(exc))
    why = rig_runnable(config)
    if why:
        devices = _probe_hardware(config) if not config.is_virtual else ()
        return Connection(None, devices, why)
    try:
        rig = build_rig(config)
    except AngvelError as exc:
        return Connection(None, (), f"the rig could not be built: {exc}")
    return Connection(rig, _bench_devices(rig))
