"""The acquisition engine in a process of its own: :class:`EngineProcess` (the window's side)
and :func:`engine_main` (the child process, running :class:`~angvel.gui.engine.EngineWorker`).

Why a process and not a thread: the engine's threads (DAQ reader, streaming detector, result
publisher, display poll) run Python most of the time. In the window's process every Python call
of the GUI thread — pyqtgraph's item callbacks during a paint — had to wait for the GIL behind
them: single paint passes took 20–30 ms and the event loop stalled for more than 50 ms at
100 bursts/s. In a process of its own the engine shares only the cores with the window.

The wire is one duplex :func:`multiprocessing.Pipe`:

- window → engine: ``(command, argument)`` — ``start`` (a :class:`~angvel.gui.engine.RunSpec`),
  ``stop``, ``connect_daq``, ``disconnect_daq``, ``unplug``, ``shutdown``;
- engine → window: ``(signal, payload)`` for each signal of :class:`~angvel.gui.engine.EngineWorker`
  (re-emitted by :attr:`EngineProcess.worker`), ``("log", (logger, level, text))`` for the
  engine's log records, and ``("bye", None)`` as its last message.

Both ends read the pipe in their own Qt event loop through a QSocketNotifier on its file
descriptor, and the window watches the child's exit through a second one on the process
sentinel — no reader threads, so no thread ever emits a Qt signal into the GUI thread. A
frame is a few tens of kB (min/max bins and the new bursts) at the engine's poll rate.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import pickle
import threading
from typing import Any

from PySide6.QtCore import QObject, QSocketNotifier, Signal

from angvel.gui.devices import FAILED, DeviceInfo
from angvel.instrument.acquire.rig import RigConfig

log = logging.getLogger(__name__)

#: EngineWorker's signals, forwarded by name.
ENGINE_SIGNALS = ("runState", "started", "stopped", "startFailed", "frame", "status", "daqInfo", "ready")
#: Niceness the engine process adds to itself (its fit processes add theirs on top). When the
#: cores are contended the window's paint gets them first: at 100 bursts/s on two cores this cut
#: the largest event-loop gap from 50–81 ms in some runs to ≤ 45 ms, with no sample lost (the
#: DAQ reader has the device FIFO and the ring's seconds to catch up; a loss would be reported).
ENGINE_NICE = 3
#: Messages read per wake-up of the window's notifier (the rest wait for the next pass of the
#: event loop, so a burst of messages never holds the GUI thread).
MAX_MESSAGES_PER_WAKE = 32


class EngineSignals(QObject):
    """The engine's signals in the window's process (the same names and payloads as
    :class:`~angvel.gui.engine.EngineWorker`'s), emitted in the GUI thread."""

    runState = Signal(str)
    started = Signal(object)  # dict: fs_hz, run_id, record_path, seconds_per_bin
    stopped = Signal(object)  # dict: ok, error, files, reason, status
    startFailed = Signal(str)
    frame = Signal(object)  # FrameBatch
    status = Signal(object)  # session.status() dict
    daqInfo = Signal(object)  # DeviceInfo
    ready = Signal(object)  # None: the engine's fit processes are up


class EngineProcess(QObject):
    """The window's handle on the engine process (see the module docstring).

    rig: the rig to run; poll_hz: the engine's display polls per second. The process starts
    at once (a second or so to import, in the background); commands sent before it is ready
    wait in the pipe. Call :meth:`shutdown` once: it returns at once and :attr:`finished`
    fires when the process has ended. If the process dies on its own, a running run is
    reported as failed (:attr:`worker`'s ``stopped`` with the error) and the next
    :meth:`start_run` starts a new process.
    """

    finished = Signal()

    def __init__(self, rig: RigConfig, parent: QObject | None = None, poll_hz: float = 30.0) -> None:
        super().__init__(parent)
        self.rig = rig
        self.poll_hz = float(poll_hz)
        self.worker = EngineSignals(self)
        self._down = False
        self.process: Any = None
        self._conn: Any = None
        self._reader: QSocketNotifier | None = None
        self._watcher: QSocketNotifier | None = None
        self._bye = False
        #: True once the engine said its fit processes are up (a start then waits only for the DAQ)
        self.ready = False
        self._spawn()

    # -- commands (return at once) ---------------------------------------------------------------

    def start_run(self, spec: Any) -> None:
        """Queue a start (a :class:`~angvel.gui.engine.RunSpec`); restarts a dead engine first."""
        if self._down:
            return
        if self.process is None:
            self._spawn()
        self._send("start", spec)

    def stop_run(self) -> None:
        """Queue a stop."""
        self._send("stop")

    def connect_daq(self) -> None:
        """Queue a DAQ connect (identity check)."""
        if not self._down and self.process is None:
            self._spawn()
        self._send("connect_daq")

    def disconnect_daq(self) -> None:
        """Queue a DAQ disconnect (stops a run)."""
        self._send("disconnect_daq")

    def simulate_daq_unplug(self) -> None:
        """Queue pulling the simulated DAQ's cable (virtual bench)."""
        self._send("unplug")

    def shutdown(self) -> None:
        """Queue: stop any run, close the DAQ, end the process. Idempotent, non-blocking."""
        if self._down:
            return
        self._send("shutdown")
        self._down = True
        if self.process is None:  # already gone
            self.finished.emit()

    def terminate(self) -> None:
        """End the process now (when it did not end by itself after :meth:`shutdown`)."""
        if self.process is not None and self.process.is_alive():
            log.error("the engine process did not end; terminating it")
            self.process.terminate()

    # -- the process ------------------------------------------------------------------------------

    def _spawn(self) -> None:
        ctx = multiprocessing.get_context("spawn")  # never fork a process that runs Qt and threads
        conn, child = ctx.Pipe(duplex=True)
        # not daemonic: the engine starts processes of its own (the fit pool)
        proc = ctx.Process(target=engine_main, args=(self.rig, self.poll_hz, child), name="angvel-engine")
        proc.start()
        child.close()
        self.process, self._conn, self._bye, self.ready = proc, conn, False, False
        self._reader = QSocketNotifier(conn.fileno(), QSocketNotifier.Type.Read, self)
        self._reader.activated.connect(self._on_readable)
        self._watcher = QSocketNotifier(proc.sentinel, QSocketNotifier.Type.Read, self)
        self._watcher.activated.connect(self._on_exit)

    def _send(self, command: str, argument: Any = None) -> None:
        if self._down or self._conn is None:
            return
        try:
            self._conn.send((command, argument))
        except (OSError, ValueError) as exc:  # the process is gone; _on_exit reports it
            log.error("engine process: %s not sent: %s", command, exc)

    def _on_readable(self, *_socket: Any) -> None:
        self._read(MAX_MESSAGES_PER_WAKE)

    def _read(self, limit: int | None) -> None:
        conn = self._conn
        if conn is None:
            return
        try:
            n = 0
            while limit is None or n < limit:
                n += 1
                if not conn.poll():
                    return
                name, payload = conn.recv()
                self._dispatch(name, payload)
        except (EOFError, OSError, pickle.UnpicklingError):  # the engine closed its end (or died mid-message)
            if self._reader is not None:
                self._reader.setEnabled(False)

    def _dispatch(self, name: str, payload: Any) -> None:
        if name == "log":
            logger, level, text = payload
            logging.getLogger(logger).log(level, "%s", text)
        elif name == "bye":
            self._bye = True
        elif name == "ready":
            self.ready = True
            self.worker.ready.emit(None)
        elif name in ENGINE_SIGNALS:
            getattr(self.worker, name).emit(payload)
        else:
            log.warning("engine process: unknown message %r ignored", name)

    def _on_exit(self, *_socket: Any) -> None:
        proc = self.process
        if proc is None:
            return
        self._read(None)  # everything it said last (the pipe ends at its exit)
        for n in (self._reader, self._watcher):
            if n is not None:
                n.setEnabled(False)
                n.deleteLater()
        self._reader = self._watcher = None
        proc.join()
        code = proc.exitcode
        if self._conn is not None:
            self._conn.close()
        self.process, self._conn = None, None
        if self._down:
            if code != 0:
                log.warning("the engine process ended with exit code %s", code)
            self.finished.emit()
            return
        if not self._bye or code != 0:
            msg = f"the engine process ended unexpectedly (exit code {code})"
            log.error("%s; a new one starts with the next run", msg)
            self.worker.runState.emit("failed")
            self.worker.daqInfo.emit(DeviceInfo("DAQ", FAILED, "", msg, f"driver {self.rig.daq.driver}"))
            self.worker.stopped.emit({"ok": False, "error": msg, "reason": "engine process ended", "files": [],
                                      "status": None})


# -- the child ------------------------------------------------------------------------------------


class _Wire:
    """The engine's end of the pipe: sends from any thread (log records come from the
    session's threads too), one message at a time."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn
        self._lock = threading.Lock()
        self.open = True

    def send(self, name: str, payload: Any) -> None:
        if not self.open:
            return
        with self._lock:
            try:
                self.conn.send((name, payload))
            except (OSError, ValueError):  # the window is gone: nothing to tell
                self.open = False


class _LogForwarder(logging.Handler):
    def __init__(self, wire: _Wire) -> None:
        super().__init__(logging.INFO)
        self.wire = wire

    def emit(self, record: logging.LogRecord) -> None:
        try:
            text = record.getMessage()
            if record.exc_info:
                text += "\n" + logging.Formatter().formatException(record.exc_info)
            self.wire.send("log", (record.name, record.levelno, text))
        except Exception:  # a log record must never break the engine
            self.handleError(record)


def engine_main(rig: RigConfig, poll_hz: float, conn: Any) -> None:
    """The engine process: a QCoreApplication running :class:`~angvel.gui.engine.EngineWorker` for
    ``rig``, its signals and log records sent on ``conn``, commands read from it (see the
    module docstring). Returns (the process exits 0) after ``shutdown`` or when the window's
    end of the pipe closes."""
    from PySide6.QtCore import QCoreApplication

    from angvel.gui.engine import EngineWorker

    if ENGINE_NICE:
        os.nice(ENGINE_NICE)
    app = QCoreApplication.instance() or QCoreApplication([])
    wire = _Wire(conn)
    root = logging.getLogger()
    root.setLevel(logging.INFO)
    root.addHandler(_LogForwarder(wire))
    worker = EngineWorker(rig, poll_hz=poll_hz)
    for name in ENGINE_SIGNALS:
        getattr(worker, name).connect(lambda *args, n=name: wire.send(n, args[0] if args else None))
    ended = {"done": False}

    def end() -> None:
        if ended["done"]:
            return
        ended["done"] = True
        reader.setEnabled(False)
        worker.shutdown()
        wire.send("bye", None)
        app.quit()

    actions = {
        "start": worker.start_run,
        "stop": lambda _arg: worker.stop_run(),
        "connect_daq": lambda _arg: worker.connect_daq(),
        "disconnect_daq": lambda _arg: worker.disconnect_daq(),
        "unplug": lambda _arg: worker.simulate_daq_unplug(),
    }

    def on_command(*_socket: Any) -> None:
        try:
            while not ended["done"] and conn.poll():
                command, arg = conn.recv()
                if command == "shutdown":
                    end()
                elif command in actions:
                    actions[command](arg)
                else:
                    logging.getLogger(__name__).warning("engine process: unknown command %r ignored", command)
        except (EOFError, OSError):  # the window is gone: stop as on shutdown
            wire.open = False
            end()

    reader = QSocketNotifier(conn.fileno(), QSocketNotifier.Type.Read)
    reader.activated.connect(on_command)
    worker.init()
    app.exec()
    wire.open = False
    conn.close()
