"""A worker thread that runs the wizard's jobs one at a time and reports through Qt signals.

The wizard has two: the *device* thread, the only one that ever calls the rig (connect, the
runs, disconnect — a rig is used from one thread), and the *compute* thread for work that
touches no device but may take a while (loading the scene, the live grid check, the preview,
writing the report). The GUI thread only submits jobs and receives their results as queued
signals; it never waits on them (the thread blocks on its queue, no polling).
"""

from __future__ import annotations

import logging
import queue
import threading
from dataclasses import dataclass
from typing import Any, Callable

from PySide6.QtCore import QObject, Signal

from angvel.instrument.errors import AngvelError

log = logging.getLogger(__name__)

#: A job: called on the worker thread with a ``report(payload)`` callback for progress.
Job = Callable[[Callable[[Any], None]], Any]


@dataclass(frozen=True, eq=False)
class JobResult:
    """The end of a job: ``tag`` as submitted, its ``value``, or ``error`` (the exception's
    message; ``expected`` False for an error that is not one of angvel's own)."""

    tag: str
    value: Any = None
    error: str = ""
    expected: bool = True

    @property
    def ok(self) -> bool:
        """True if the job returned."""
        return not self.error


class JobSignals(QObject):
    """Signals of a :class:`JobThread`; lives on the GUI thread, so emits from the worker
    thread are queued to it."""

    progress = Signal(str, object)  # tag, payload
    done = Signal(object)  # JobResult
    stopped = Signal()  # the thread has ended


_STOP = object()


class JobThread:
    """A named daemon thread running submitted jobs in order.

    name: thread name; parent: QObject owning the signals; on_stop: called on the thread
    when it ends (to release what its jobs opened). Jobs never raise into the thread: their
    exceptions become :class:`JobResult` errors.
    """

    def __init__(self, name: str, parent: QObject | None = None, on_stop: Callable[[], None] | None = None) -> None:
        self.signals = JobSignals(parent)
        self._on_stop = on_stop
        self._queue: queue.Queue[Any] = queue.Queue()
        self._busy = threading.Event()
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    @property
    def busy(self) -> bool:
        """True while a job runs."""
        return self._busy.is_set()

    def submit(self, tag: str, job: Job) -> None:
        """Queue ``job``; its result arrives as ``signals.done`` with ``tag``."""
        self._queue.put((tag, job))

    @property
    def alive(self) -> bool:
        """True until the thread has ended."""
        return self._thread.is_alive()

    def stop(self, timeout_s: float = 5.0) -> bool:
        """Let the queued jobs finish, end the thread; wait up to ``timeout_s`` (s) for it.
        Returns True if the thread ended."""
        self._queue.put(_STOP)
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def _emit(self, signal: Any, *args: Any) -> None:
        try:
            signal.emit(*args)
        except RuntimeError:  # the wizard was deleted while the job ran: nobody to tell
            log.debug("job result dropped: its receiver is gone")

    def _loop(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                if self._on_stop is not None:
                    try:
                        self._on_stop()
                    except Exception:  # closing at the end: log, nothing else to do
                        log.exception("closing after the last job failed")
                self._emit(self.signals.stopped)
                return
            tag, job = item
            self._busy.set()
            try:
                value = job(lambda payload, tag=tag: self._emit(self.signals.progress, tag, payload))
                result = JobResult(tag, value)
            except AngvelError as exc:
                result = JobResult(tag, error=str(exc))
            except Exception as exc:  # shown on the page, never a crash of the window
                log.exception("wizard job %r failed", tag)
                result = JobResult(tag, error=f"{type(exc).__name__}: {exc}", expected=False)
            finally:
                self._busy.clear()
            self._emit(self.signals.done, result)
