"""The device thread: SLM and DMD connect/disconnect and health polls off the GUI thread.

:class:`DeviceWorker` lives in its own QThread and holds the :class:`~angvel.gui.devices.DeviceHandle`
objects; :class:`DeviceManager` (GUI thread) sends it commands as queued signals and
re-emits every :class:`~angvel.gui.devices.DeviceInfo` it reports. A QTimer in the device thread
polls each connected device every ``poll_s`` (s), so an unplugged DMD turns ``failed`` in the
panel without anyone pressing a button, and a hung device call stalls only this thread.

Panels that do more with a device than connect it (the SLM panel: design, show and read back a
hologram) submit a *job* (:meth:`DeviceManager.submit`): a function of the handles run in the
device thread, whose :class:`DeviceJobResult` comes back as :attr:`DeviceManager.jobDone`. A
panel keeps at most one job of its own pending (its buttons are disabled until the result
arrives), so the queue of jobs stays as short as the number of panels.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from PySide6.QtCore import QObject, QTimer, Signal, Slot

from angvel.gui.devices import CONNECTING, DEVICE_ERRORS, DeviceHandle, DeviceInfo
from angvel.gui.threads import retire_worker, start_worker_thread

log = logging.getLogger(__name__)


#: A device job: called in the device thread with the handles (name → DeviceHandle).
DeviceJob = Callable[[Mapping[str, DeviceHandle]], Any]


@dataclass(frozen=True, eq=False)
class DeviceJobResult:
    """The end of a device job: ``tag`` as submitted, its ``value``, or ``error`` (the
    exception as "Type: message")."""

    tag: str
    value: Any = None
    error: str = ""

    @property
    def ok(self) -> bool:
        """True if the job returned."""
        return not self.error


class DeviceWorker(QObject):
    """Runs device calls in the device thread (see the module docstring)."""

    info = Signal(object)  # DeviceInfo
    jobDone = Signal(object)  # DeviceJobResult

    def __init__(self, handles: Mapping[str, DeviceHandle], poll_s: float = 1.0) -> None:
        super().__init__()
        self.handles = dict(handles)
        self.poll_ms = max(50, int(poll_s * 1000))
        self._timer: QTimer | None = None

    @Slot()
    def init(self) -> None:
        """Make the poll timer (in this thread) and report every device."""
        self._timer = QTimer(self)
        self._timer.setInterval(self.poll_ms)
        self._timer.timeout.connect(self._poll)
        self._timer.start()
        for h in self.handles.values():
            self.info.emit(h.info())

    @Slot(str)
    def connect_device(self, name: str) -> None:
        """Connect ``name`` (emits ``connecting``, then the result)."""
        h = self.handles.get(name)
        if h is None:
            return
        self.info.emit(DeviceInfo(name, CONNECTING))
        self.info.emit(h.connect())

    @Slot(str)
    def disconnect_device(self, name: str) -> None:
        """Disconnect ``name``."""
        h = self.handles.get(name)
        if h is not None:
            self.info.emit(h.disconnect())

    @Slot(object)
    def run_call(self, call: Callable[[], Any]) -> None:
        """Run ``call`` here (fault injection on the virtual bench: pull a cable), then poll."""
        try:
            call()
        except Exception as exc:  # a fault hook of a simulator: show it, keep the thread alive
            log.error("device action failed: %s", exc)
        self._poll()

    @Slot(object)
    def run_job(self, item: tuple[str, DeviceJob]) -> None:
        """Run a panel's job here; its result (or error) goes out as ``jobDone``, then every
        connected device is polled (the job may have changed what it shows)."""
        tag, job = item
        try:
            result = DeviceJobResult(tag, job(self.handles))
        except DEVICE_ERRORS as exc:
            result = DeviceJobResult(tag, error=f"{type(exc).__name__}: {exc}")
        except Exception as exc:  # a bug in a job: shown in the panel and logged, the thread lives on
            log.exception("device job %r failed", tag)
            result = DeviceJobResult(tag, error=f"{type(exc).__name__}: {exc}")
        self.jobDone.emit(result)
        self._poll()

    @Slot()
    def shutdown(self) -> None:
        """Close every device, then end the thread (see :mod:`angvel.gui.threads`)."""
        if self._timer is not None:
            self._timer.stop()
        for h in self.handles.values():
            h.close()
        retire_worker(self)

    def _poll(self) -> None:
        for h in self.handles.values():
            if h.device is not None:
                self.info.emit(h.check())


class DeviceManager(QObject):
    """GUI-thread handle on the device thread. ``handles``: name → DeviceHandle (SLM, DMD).
    :meth:`shutdown` returns at once; :attr:`finished` fires when the thread has ended."""

    info = Signal(object)
    jobDone = Signal(object)  # DeviceJobResult
    finished = Signal()
    _connect = Signal(str)
    _disconnect = Signal(str)
    _call = Signal(object)
    _job = Signal(object)
    _shutdown = Signal()

    def __init__(self, handles: Mapping[str, DeviceHandle], parent: QObject | None = None, poll_s: float = 1.0) -> None:
        super().__init__(parent)
        self.names = list(handles)
        self.worker = DeviceWorker(handles, poll_s)
        self.worker.info.connect(self.info)
        self.worker.jobDone.connect(self.jobDone)
        self._connect.connect(self.worker.connect_device)
        self._disconnect.connect(self.worker.disconnect_device)
        self._call.connect(self.worker.run_call)
        self._job.connect(self.worker.run_job)
        self._shutdown.connect(self.worker.shutdown)
        self._down = False
        self.thread = start_worker_thread(self.worker, "angvel-devices")
        self.thread.finished.connect(self.finished)

    def connect_device(self, name: str) -> None:
        """Queue a connect."""
        if not self._down:
            self._connect.emit(name)

    def disconnect_device(self, name: str) -> None:
        """Queue a disconnect."""
        if not self._down:
            self._disconnect.emit(name)

    def run_in_device_thread(self, call: Callable[[], Any]) -> None:
        """Queue ``call`` in the device thread (simulated faults)."""
        if not self._down:
            self._call.emit(call)

    def submit(self, tag: str, job: DeviceJob) -> bool:
        """Queue ``job`` in the device thread; its result arrives as ``jobDone`` with ``tag``.
        Returns False (nothing queued) once the thread is shutting down."""
        if self._down:
            return False
        self._job.emit((tag, job))
        return True

    def shutdown(self) -> None:
        """Queue closing every device and ending the thread (idempotent, non-blocking)."""
        if self._down:
            return
        self._down = True
        self._shutdown.emit()  # the worker's shutdown ends the thread

    def wait(self, timeout_ms: int) -> bool:
        """Block until the thread has ended (app exit only)."""
        return self.thread.wait(timeout_ms)



