"""The life of a worker QObject in its own QThread (the engine's and the devices').

:func:`start_worker_thread` moves a worker into a new, started QThread whose ``started``
signal calls the worker's ``init`` slot. The worker's ``shutdown`` slot ends with
:func:`retire_worker`, which hands the worker back to the GUI thread and ends its own thread;
the QThread's ``finished`` signal then says the worker is done.

Why a worker is never ``deleteLater``-ed in its thread: destroying a QObject made in Python
in a worker thread makes PySide6 take the GIL inside QObject's destructor while Qt's
signal–slot locks are held. A GUI thread that holds the GIL and connects a signal at that
moment (``QTimer.singleShot`` does) waits on one of those locks: both threads wait forever
(seen in CI, on closing a window). Back in the GUI thread, the worker is destroyed there, by
Python, which already holds the GIL.
"""

from __future__ import annotations

from PySide6.QtCore import QCoreApplication, QObject, QThread


def start_worker_thread(worker: QObject, name: str) -> QThread:
    """Move ``worker`` (no parent) into a new QThread called ``name`` and start it; the
    thread's ``started`` signal calls ``worker.init()``. Returns the thread (keep a reference:
    it has no parent)."""
    thread = QThread()
    thread.setObjectName(name)
    worker.moveToThread(thread)
    thread.started.connect(worker.init)
    thread.start()
    return thread


def retire_worker(worker: QObject) -> None:
    """The last call of a worker's ``shutdown`` slot, in the worker's thread: move the worker
    (and its children, e.g. stopped QTimers) to the application's thread and end this thread's
    event loop (the QThread then emits ``finished``)."""
    app = QCoreApplication.instance()
    if app is not None:
        worker.moveToThread(app.thread())
    QThread.currentThread().quit()
