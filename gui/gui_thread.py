"""Qt devices used from worker threads: the calls run on the GUI thread, the waiting does not.

A Qt SLM (:class:`angvel.drivers.slm.qt_slm.QtSLM`) and a Qt video port are full-screen Qt
windows: they must be created, painted and read back on the GUI thread. The device thread of
the lab window and the wizard's device thread call devices from their own threads, and a
video played by :class:`angvel.drivers.dmd.qt_video.QtVideoPort` blocks its caller for the whole
video. This module lets worker threads use such devices without the GUI thread ever waiting:

- :class:`GuiThreadCaller` (made in the GUI thread) runs a function there and hands its result
  back to the worker thread that asked, which waits (with a deadline) on a future; the GUI
  thread only runs the short call when its event loop gets to it.
- :class:`GuiThreadSlm` is an SLM whose device lives on the GUI thread: ``open``, ``show``,
  ``read_back``, ``identity`` and ``close`` run there; the liquid crystal's settle time is
  waited out on the calling (worker) thread, so the device is made with ``settle_s = 0``, and
  the bit-for-bit check of what the screen shows is made there too (the driver's own check
  converts and compares the whole RGB read-back on the GUI thread: ~25 ms for the SDE1024;
  reading it back there takes ~2 ms), so the device is made with ``verify = False``.
- :class:`GuiThreadVideoPort` is the DMD's video port as a pixel-exact window on a screen
  (:class:`angvel.drivers.display.qt.PixelExactDisplay`). :meth:`~GuiThreadVideoPort.play`,
  called from a worker thread, has the GUI thread show each video frame at its due time from
  a single-shot precise QTimer (one frame per timer event, a few ms each) and blocks only the
  worker until the video and its dark frame are shown; it returns the flip times as
  :class:`~angvel.drivers.dmd.qt_video.PlayRecord`, as QtVideoPort does, so
  :class:`angvel.drivers.bench.HardwareRig` records with it unchanged.

Never block the GUI thread on a worker that may call it (e.g. ``thread.join()`` on the GUI
thread): the worker's call would wait for the GUI thread until its deadline.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import CancelledError, Future
from typing import Any

import numpy as np
from PySide6.QtCore import QObject, Qt, QThread, QTimer, Signal, Slot

from angvel.instrument.errors import AngvelError

log = logging.getLogger(__name__)

#: Longest a worker waits for a short call on the GUI thread, s.
CALL_TIMEOUT_S = 30.0
#: Extra time a worker waits beyond a video's own duration for it to be played, s.
PLAY_MARGIN_S = 30.0
#: Read-back checks of a video: the first frame of every video, every frame, or none.
VERIFY_MODES = ("first", "all", "none")


class GuiThreadError(AngvelError):
    """A call that had to run on the GUI thread could not (no answer in time, or the caller
    is closed)."""


class GuiThreadCaller(QObject):
    """Runs functions on the thread this object lives in (make it in the GUI thread).

    :meth:`call` from another thread posts the function as a queued signal and waits for its
    result (or its exception) on a future, at most ``timeout_s``; from the GUI thread it calls
    the function directly. :meth:`close` makes later calls fail at once. A worker waits for
    each call before it makes the next (:meth:`submit` is used by the video port only, one
    video at a time), so at most one call per worker thread is ever queued.
    """

    _post = Signal(object)

    def __init__(self, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self._closed = False
        self._post.connect(self._run, Qt.ConnectionType.QueuedConnection)

    @property
    def on_gui_thread(self) -> bool:
        """True when called from the thread this caller lives in."""
        return QThread.currentThread() is self.thread()

    def call(self, fn: Callable[..., Any], *args: Any, timeout_s: float = CALL_TIMEOUT_S) -> Any:
        """``fn(*args)`` on the GUI thread; returns its result or raises its exception. Raises
        GuiThreadError if the GUI thread did not run it within ``timeout_s`` (s; the call is
        then cancelled) or the caller is closed."""
        if self.on_gui_thread:
            return fn(*args)
        future = self.submit(fn, *args)
        return wait_future(future, timeout_s, getattr(fn, "__name__", "call"))

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        """Post ``fn(*args)`` to the GUI thread; returns its future (not waited on). Raises
        GuiThreadError if the caller is closed."""
        if self._closed:
            raise GuiThreadError("the GUI thread's caller is closed (the window or wizard was closed)")
        future: Future = Future()
        self._post.emit((fn, args, future))
        return future

    def close(self) -> None:
        """Refuse further calls (those already posted still run)."""
        self._closed = True

    @Slot(object)
    def _run(self, item: tuple[Callable[..., Any], tuple, Future]) -> None:
        fn, args, future = item
        if not future.set_running_or_notify_cancel():
            return  # its worker gave up waiting
        try:
            future.set_result(fn(*args))
        except BaseException as exc:  # handed to the worker that asked
            future.set_exception(exc)


def wait_future(future: Future, timeout_s: float, what: str) -> Any:
    """The result of ``future`` within ``timeout_s`` (s), cancelling it if it has not started.
    Raises GuiThreadError on the deadline, the call's own exception otherwise."""
    try:
        return future.result(timeout=timeout_s)
    except TimeoutError:
        future.cancel()
        raise GuiThreadError(f"the GUI thread did not run {what} within {timeout_s:g} s") from None
    except CancelledError:
        raise GuiThreadError(f"{what} was cancelled on the GUI thread") from None


class GuiThreadSlm:
    """An SLM whose device must live on the GUI thread (a :class:`~angvel.drivers.slm.qt_slm.QtSLM`),
    used from any thread with the interface of :class:`~angvel.drivers.slm.base.SpatialLightModulator`.

    device: the (closed) SLM, made with ``settle_s = 0`` (and ``verify = False``); settle_s: how
    long to wait after a new frame for the liquid crystal (s), on the calling thread (on the GUI
    thread it is not waited: it would freeze the window); verify: read every frame back from
    the screen (the device's ``read_back()``) and compare it on the calling thread; label: how
    messages name it (default: the driver's class and panel).
    """

    def __init__(self, caller: GuiThreadCaller, device: Any, settle_s: float = 0.0, *, verify: bool = True,
                 label: str = "") -> None:
        self.caller = caller
        self.device = device
        self.label = label or f"{type(device).__name__} {device.constraints.name}"
        self.settle_s = max(0.0, float(settle_s))
        self.verify = bool(verify) and hasattr(device, "read_back")

    @property
    def constraints(self) -> Any:
        """The panel specification (:class:`~angvel.instrument.optics.slm_models.SLMModel`)."""
        return self.device.constraints

    @property
    def is_open(self) -> bool:
        """True while the device is open."""
        return bool(self.device.is_open)

    @property
    def frame(self) -> np.ndarray | None:
        """The gray frame last shown, or None."""
        return self.device.frame

    def open(self) -> None:
        """Open the device's window (GUI thread)."""
        self.caller.call(self.device.open)

    def close(self) -> None:
        """Close the device's window (GUI thread; idempotent)."""
        self.caller.call(self.device.close)

    def show(self, hologram: Any) -> None:
        """Show a hologram or gray frame (GUI thread), check the screen's read-back bit for
        bit (``verify``), then wait ``settle_s`` on this thread. Raises the driver's errors,
        DisplayVerificationError naming the first differing pixel."""
        self.caller.call(self.device.show, hologram)
        if self.verify:
            want = self.device.frame
            got = self.read_back()
            if want is not None and not np.array_equal(want, got):
                from angvel.drivers.display.errors import DisplayVerificationError
                from angvel.drivers.display.frames import compare_frames

                raise DisplayVerificationError(
                    f"{self!r} does not show the frame bit for bit: "
                    f"{compare_frames(np.asarray(want, dtype=np.uint8), _rgb_of(got))}")
        if self.settle_s > 0 and not self.caller.on_gui_thread:
            time.sleep(self.settle_s)

    def read_back(self) -> np.ndarray:
        """The gray frame the screen shows now (GUI thread)."""
        return self.caller.call(self.device.read_back)

    def identity(self) -> Any:
        """The device's :class:`~angvel.drivers.slm.base.SLMIdentity`."""
        return self.caller.call(self.device.identity)

    def __enter__(self) -> GuiThreadSlm:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"{self.label} (a window on the GUI thread)"


def _rgb_of(gray: np.ndarray) -> np.ndarray:
    """(H, W, 3) of a gray read-back, for the display's comparison message."""
    g = np.asarray(gray, dtype=np.uint8)
    return np.repeat(g[:, :, None], 3, axis=2) if g.ndim == 2 else g


def gui_thread_slm(config: Any, caller: GuiThreadCaller, sink: Any = None) -> GuiThreadSlm:
    """The ``qt`` SLM of a rig description's ``[slm]`` (``kind``, ``model``, ``screen``,
    ``serial``, ``settle_s``) as a closed :class:`GuiThreadSlm`: the
    :class:`~angvel.drivers.slm.qt_slm.QtSLM` the rig composition makes, but with its settle time
    waited on the calling thread; ``sink``: what is plugged into its screen
    (:data:`angvel.drivers.display.qt.ScreenSink`; the composed rig's ``screen_sink("slm")``).
    Raises the driver's errors (a panel a window cannot show)."""
    from angvel.drivers.slm.qt_slm import QtSLM
    from angvel.instrument.optics.slm_models import slm_model

    s = config.slm
    if s is None or s.kind != "qt":
        raise GuiThreadError(f"the rig's SLM is not a Qt window (slm.kind = {getattr(s, 'kind', None)!r})")
    device = QtSLM(slm_model(s.model), s.screen, serial=s.serial, settle_s=0.0, verify=False, sink=sink)
    return GuiThreadSlm(caller, device, s.settle_s, label=f"the {s.model} on screen {s.screen!r}")


class GuiThreadVideoPort:
    """The DMD's video port as a pixel-exact full-screen window on ``screen`` (a name or an
    index), shown by the GUI thread and played from a worker thread (module docstring).

    verify: "first" (read back the first frame of every video, and every dark frame), "all"
    or "none"; sink: what is plugged into the screen (:data:`angvel.drivers.display.qt.ScreenSink`;
    the composed rig's ``screen_sink("display")``). Raises GuiThreadError for an unknown verify
    mode; on open, the display's errors (ScreenNotFoundError, DisplayGeometryError).
    """

    def __init__(self, caller: GuiThreadCaller, screen: str | int, *, verify: str = "first",
                 sink: Any = None) -> None:
        if verify not in VERIFY_MODES:
            raise GuiThreadError(f"verify must be one of {', '.join(VERIFY_MODES)}, got {verify!r}")
        self.caller = caller
        self.screen = screen
        self.verify = verify
        self.sink = sink
        self._display: Any = None  # a PixelExactDisplay, touched on the GUI thread only
        self._playing = threading.Lock()
        self.frames_shown = 0

    def __repr__(self) -> str:
        return f"video port on screen {self.screen!r} (GUI thread)"

    # -- GUI thread -------------------------------------------------------------------------------

    def _open(self) -> None:
        from angvel.drivers.display.qt import PixelExactDisplay

        if self._display is None:
            display = PixelExactDisplay(self.screen, verify=False, sink=self.sink)  # checked in _show
            info = display.open()
            self._display = display
            self._show(np.zeros((info.height, info.width, 3), dtype=np.uint8), True)

    def _close(self) -> None:
        display, self._display = self._display, None
        if display is not None:
            display.close()

    def _show(self, frame: np.ndarray, verify: bool) -> float:
        # the display's own check converts the read-back to compare it (~25 ms for a 912 x 1140
        # frame); an equal read-back is compared in ~2 ms here, the slow message only on a difference.
        # Returns when the frame was painted (host monotonic clock, s): the flip time.
        display = self._display
        if display is None:
            raise GuiThreadError(f"the video port on screen {self.screen!r} is not open")
        display.verify = False
        display.show(frame)
        self.frames_shown += 1
        shown_at = display.shown_at
        if verify:
            shown = display.read_back()
            if not np.array_equal(shown, frame):
                from angvel.drivers.display.errors import DisplayVerificationError
                from angvel.drivers.display.frames import compare_frames

                raise DisplayVerificationError(f"screen {self.screen!r} does not show the video frame bit for bit: "
                                               f"{compare_frames(frame, shown)}")
        return shown_at

    def _start(self, video: Any, done: Future) -> None:
        _Playback(self, video, done).start()

    # -- any thread -------------------------------------------------------------------------------

    @property
    def is_open(self) -> bool:
        """True while the window is open."""
        return self._display is not None

    def open(self) -> None:
        """Open the full-screen window showing a dark frame (idempotent)."""
        self.caller.call(self._open)

    def close(self) -> None:
        """Close the window (idempotent)."""
        self.caller.call(self._close)

    def blank(self, shape: tuple[int, int, int] = (1140, 912, 3)) -> None:
        """Show an all-dark frame (every mirror off), checked by read-back."""
        self.caller.call(self._show, np.zeros(shape, dtype=np.uint8), True)

    def play(self, video: Any) -> Any:
        """Show every frame of ``video`` (a :class:`~angvel.drivers.dmd.video.DmdVideo`) for its
        VSYNC count, then a dark frame; returns the flip times
        (:class:`~angvel.drivers.dmd.qt_video.PlayRecord`, host monotonic clock). Blocks the
        calling thread for the video's duration; the GUI thread shows the frames from its event
        loop. Raises GuiThreadError when called on the GUI thread (it would freeze the
        window) or when the video was not played in time, the display's errors as they come."""
        if self.caller.on_gui_thread:
            raise GuiThreadError("play() blocks for the whole video: call it from a worker thread")
        schedule = video.display_schedule()
        duration = sum(h for _, h in schedule) / float(video.playback.video_rate_hz)
        with self._playing:
            finished: Future = Future()
            started = self.caller.submit(self._start, video, finished)
            wait_future(started, CALL_TIMEOUT_S, "the start of a video")
            return wait_future(finished, duration + PLAY_MARGIN_S, "a video")


class _Playback(QObject):
    """One video on the GUI thread: a single-shot precise timer shows frame k at
    t0 + (VSYNCs before k) / video rate, records when it was shown, then the dark frame."""

    def __init__(self, port: GuiThreadVideoPort, video: Any, done: Future) -> None:
        super().__init__(port.caller)
        self.port = port
        self.video = video
        self.done = done
        self.schedule = video.display_schedule()
        self.vsync_s = 1.0 / float(video.playback.video_rate_hz)
        self.flips: list[float] = []
        self.k = 0
        self.due = 0.0
        self.timer = QTimer(self)
        self.timer.setSingleShot(True)
        self.timer.setTimerType(Qt.TimerType.PreciseTimer)
        self.timer.timeout.connect(self._step)

    def start(self) -> None:
        """Show the first frame now."""
        self.due = time.monotonic()
        self.timer.start(0)

    def _step(self) -> None:
        try:
            if self.done.cancelled():  # its worker gave up: dark mirrors, no more frames
                self.port._show(np.zeros(self.video.shape, dtype=np.uint8), False)
                self.deleteLater()
                return
            if self.k < len(self.schedule):
                i, hold = self.schedule[self.k]
                verify = self.port.verify == "all" or (self.port.verify == "first" and self.k == 0)
                self.flips.append(self.port._show(self.video.video_frame(i), verify))
                self.k += 1
                self.due += hold * self.vsync_s
                self.timer.start(max(0, int(round(1000.0 * (self.due - time.monotonic())))))
                return
            self.port._show(np.zeros(self.video.shape, dtype=np.uint8), True)
        except BaseException as exc:  # handed to the worker waiting on the video
            self._finish(exc)
            return
        from angvel.drivers.dmd.qt_video import PlayRecord

        self._finish(PlayRecord(np.array(self.flips, dtype=np.float64), self.vsync_s))

    def _finish(self, outcome: Any) -> None:
        if not self.done.done():
            if isinstance(outcome, BaseException):
                self.done.set_exception(outcome)
            else:
                self.done.set_result(outcome)
        self.deleteLater()
