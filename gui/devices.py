"""The SLM and DMD as the device panel sees them (no Qt here).

A :class:`DeviceHandle` wraps one device behind four calls — :meth:`~DeviceHandle.connect`,
:meth:`~DeviceHandle.disconnect`, :meth:`~DeviceHandle.check` (a health poll) and
:meth:`~DeviceHandle.info` — each of which may block on the device (USB transfers, building
the SLM's optics), so they are only ever called from the device thread
(:mod:`angvel.gui.device_worker`), never from the GUI thread. Every call returns a
:class:`DeviceInfo` snapshot; a failure is caught (AngvelError family and OS errors) and
becomes ``state = "failed"`` with the message as ``error``, so the panel shows it.

The DAQ is not here: the acquisition engine owns it (:mod:`angvel.gui.engine`).
:func:`rig_device_handles` makes the SLM and DMD rows a rig file describes (``[slm]``,
``[dmd]``, ``[display]``); a Qt SLM is a window on the GUI thread, so its handle's device is a
:class:`~angvel.gui.gui_thread.GuiThreadSlm` (its calls still come from the device thread).
"""

from __future__ import annotations

import abc
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from angvel.instrument.errors import AngvelError

log = logging.getLogger(__name__)

#: Device states shown in the panel.
ABSENT = "absent"
DISCONNECTED = "disconnected"
CONNECTING = "connecting"
CONNECTED = "connected"
RUNNING = "running"
FAILED = "failed"


@dataclass(frozen=True)
class DeviceInfo:
    """What the device panel shows for one device: ``name`` (SLM, DMD, DAQ), ``state`` (one
    of the module's state names or a run state), ``identity`` (as the device reports it),
    ``error`` (the last error, "" if none), ``detail`` (a short extra line) and
    ``diagnostics`` (the driver's own (label, text) pairs, shown as they are)."""

    name: str
    state: str
    identity: str = ""
    error: str = ""
    detail: str = ""
    diagnostics: tuple[tuple[str, str], ...] = ()


#: Errors a device call may raise that the panel shows instead of propagating.
DEVICE_ERRORS: tuple[type[BaseException], ...] = (AngvelError, OSError, RuntimeError, ValueError)


class DeviceHandle(abc.ABC):
    """One device of the panel. ``name``: its label; ``factory``: makes the (closed) device
    object, or raises (None: the rig has no such device; ``absent`` says why). Not
    thread-safe: use it from one thread."""

    def __init__(self, name: str, factory: Callable[[], Any] | None, absent: str = "not part of this rig") -> None:
        self.name = name
        self.factory = factory
        self.absent = absent
        self.device: Any = None
        self.error = ""
        #: The driver's diagnostics as last read by :meth:`_state` (cleared on disconnect).
        self.diagnostics: tuple[tuple[str, str], ...] = ()

    # -- to implement -----------------------------------------------------------------------

    @abc.abstractmethod
    def _open(self, device: Any) -> None:
        """Open ``device`` (raises on failure)."""

    @abc.abstractmethod
    def _close(self, device: Any) -> None:
        """Close ``device`` (best effort)."""

    @abc.abstractmethod
    def _identity(self, device: Any) -> str:
        """The open device's identity as one line."""

    @abc.abstractmethod
    def _state(self, device: Any) -> tuple[str, str]:
        """(state, detail) of the open device; may raise when the device is gone."""

    # -- used by the device thread --------------------------------------------------------------

    def connect(self) -> DeviceInfo:
        """Make and open the device (idempotent); errors become the ``failed`` state."""
        if self.factory is None:
            return self.info()
        if self.device is not None:
            return self.info()
        try:
            dev = self.factory()
            self._open(dev)
        except DEVICE_ERRORS as exc:
            self.error = f"{type(exc).__name__}: {exc}"
            log.error("%s: connect failed: %s", self.name, exc)
            return DeviceInfo(self.name, FAILED, "", self.error)
        self.device = dev
        self.error = ""
        log.info("%s connected: %s", self.name, self._safe_identity())
        return self.info()

    def disconnect(self) -> DeviceInfo:
        """Close the device (idempotent; a close that fails is logged, the device is dropped)."""
        dev, self.device = self.device, None
        self.diagnostics = ()
        if dev is not None:
            try:
                self._close(dev)
            except DEVICE_ERRORS as exc:
                log.warning("%s: close failed: %s", self.name, exc)
            log.info("%s disconnected", self.name)
        return self.info()

    def check(self) -> DeviceInfo:
        """A health poll: reads the device's state; an error marks it ``failed`` (it stays
        connected until disconnected, so the user sees what broke)."""
        return self.info()

    def info(self) -> DeviceInfo:
        """The current snapshot (reads the device's state; errors become ``failed``)."""
        if self.factory is None:
            return DeviceInfo(self.name, ABSENT, "", "", self.absent)
        if self.device is None:
            return DeviceInfo(self.name, DISCONNECTED, "", self.error)  # the last error stays shown
        try:
            state, detail = self._state(self.device)
        except DEVICE_ERRORS as exc:
            msg = f"{type(exc).__name__}: {exc}"
            if msg != self.error:
                log.error("%s: %s", self.name, exc)
            self.error = msg
            return DeviceInfo(self.name, FAILED, self._safe_identity(), self.error)
        error = self.error if state == FAILED else ""
        return DeviceInfo(self.name, state, self._safe_identity(), error, detail, self.diagnostics)

    def close(self) -> None:
        """Release the device at shutdown."""
        self.disconnect()

    def _safe_identity(self) -> str:
        try:
            return self._identity(self.device) if self.device is not None else ""
        except DEVICE_ERRORS as exc:
            return f"(identity unavailable: {exc})"


class SlmHandle(DeviceHandle):
    """An SLM (:class:`angvel.drivers.slm.base.SpatialLightModulator`)."""

    def __init__(self, factory: Callable[[], Any] | None, name: str = "SLM", absent: str = "not part of this rig") -> None:
        super().__init__(name, factory, absent)
        self._ident = ""

    def _open(self, device: Any) -> None:
        device.open()
        i = device.identity()
        self._ident = f"{i.vendor} {i.model} ({i.driver}), s/n {i.serial}"

    def _close(self, device: Any) -> None:
        device.close()

    def _identity(self, device: Any) -> str:
        return self._ident

    def _state(self, device: Any) -> tuple[str, str]:
        if not device.is_open:
            return FAILED, ""
        m = device.constraints
        shown = "showing a hologram" if device.frame is not None else "no hologram shown"
        return CONNECTED, f"{m.width}×{m.height} px, {m.bit_depth}-bit; {shown}"


class DmdHandle(DeviceHandle):
    """A DMD (:class:`angvel.drivers.dmd.base.DmdDevice`, e.g. the LightCrafter 4500), through the
    base interface only: identity, playback status and the driver's diagnostics. The health
    poll reads the status (and the diagnostics) from the device, so an unplugged device shows
    as failed. ``video_port``: where its video frames come from, shown in the detail line."""

    def __init__(self, factory: Callable[[], Any] | None, name: str = "DMD", absent: str = "not part of this rig",
                 video_port: str = "") -> None:
        super().__init__(name, factory, absent)
        self._ident = ""
        self.video_port = video_port

    def _open(self, device: Any) -> None:
        device.open()
        try:
            self._ident = str(device.identity())
        except DEVICE_ERRORS as exc:
            # the next health poll shows the failure; the row still says which driver it is
            log.warning("%s: identity unavailable: %s", self.name, exc)
            self._ident = type(device).__name__

    def _close(self, device: Any) -> None:
        device.close()

    def _identity(self, device: Any) -> str:
        return self._ident

    def _state(self, device: Any) -> tuple[str, str]:
        state = device.state.value
        if state in ("closed", "failed"):
            return FAILED if state == "failed" else DISCONNECTED, ""
        st = device.status()  # raises a DmdUsbError when the device is gone
        self.diagnostics = tuple(device.diagnostics().items())
        c = device.constraints
        play = st.state.value + ("" if st.healthy else ", device fault")
        port = f"; video port {self.video_port}" if self.video_port else ""
        return (RUNNING if st.running else CONNECTED), f"{c.columns}×{c.rows} mirrors; {play}{port}"


def virtual_slm_factory(imperfections: str = "default") -> Callable[[], Any]:
    """A factory of the virtual bench's SLM (the simulated SDE1024 behind its optics, with the
    bench's ``imperfections``, "default" or "none")."""

    def make() -> Any:
        from angvel.drivers.bench import BenchImperfections, BenchOptics, make_simulated_slm

        return make_simulated_slm(BenchOptics(), BenchImperfections.named(imperfections))

    return make


def virtual_dmd_factory(backend: Any | None = None) -> tuple[Callable[[], Any], Any]:
    """A factory of the virtual bench's DMD: the real LightCrafter 4500 driver on the DLPC350
    emulator's pyusb backend. Returns (factory, backend) — the backend's fault hooks
    (``disconnect()``/``reconnect()``) simulate pulling the USB cable."""
    from angvel.drivers.dmd.emulator_usb import SimulatedDlpc350Backend

    be = backend if backend is not None else SimulatedDlpc350Backend()

    def make() -> Any:
        from angvel.drivers.dmd.lightcrafter import LightCrafter4500

        return LightCrafter4500(backend=be)

    return make, be


def rig_device_handles(config: Any, *, virtual: bool, caller: Any) -> tuple[SlmHandle, DmdHandle, Any]:
    """The SLM and DMD rows of the lab window for the rig description ``config`` (a
    :class:`~angvel.instrument.acquire.rig.RigConfig`); returns (slm, dmd, backend), backend the
    emulated DMD's USB backend (its fault hooks) or None.

    ``[slm]``: ``simulated`` — the virtual bench's simulated SDE1024 (with ``rig.imperfections``);
    ``qt`` — the panel as a full-screen window on ``slm.screen``, on the GUI thread through
    ``caller`` (a :class:`~angvel.gui.gui_thread.GuiThreadCaller`); ``external`` — absent (angvel
    does not drive it). ``[dmd]``: ``simulated`` — the LightCrafter 4500 driver on the DLPC350
    emulator's pyusb backend; ``lightcrafter`` — the rig's LightCrafter 4500 as
    :func:`angvel.drivers.compose.build_rig` makes it (over USB, or with ``dmd.transport =
    "emulated"`` over pyusb on the DLPC350 emulator's backend), with ``[display]``'s screen in
    its detail.
    A rig without a section has that row absent, except on the built-in virtual bench
    (``virtual``), whose rows are the simulated devices. Each device is made when its row
    connects, in the device thread.
    """
    slm_s, dmd_s, display = config.slm, config.dmd, config.display
    imperfections = getattr(config, "imperfections", "default")
    if slm_s is None:
        slm = SlmHandle(virtual_slm_factory(imperfections) if virtual else None)
    elif slm_s.kind == "simulated":
        slm = SlmHandle(virtual_slm_factory(imperfections))
    elif slm_s.kind == "qt":
        def make_qt_slm() -> Any:
            from angvel.gui.gui_thread import gui_thread_slm

            return gui_thread_slm(config, caller)

        slm = SlmHandle(make_qt_slm)
    else:
        slm = SlmHandle(None, absent=f"{slm_s.kind} SLM: not driven by angvel")
    backend = None
    if dmd_s is None and not virtual:
        dmd = DmdHandle(None)
    elif dmd_s is None or dmd_s.kind == "simulated":
        factory, backend = virtual_dmd_factory()
        dmd = DmdHandle(factory)
    else:
        def make_lightcrafter() -> Any:
            from angvel.drivers.compose import build_rig

            return build_rig(config).dmd

        screen = f"on screen {display.screen!r}" if display is not None and display.screen is not None else ""
        dmd = DmdHandle(make_lightcrafter, video_port=screen)
    return slm, dmd, backend
