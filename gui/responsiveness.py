"""How responsive the window stays during a run: the measure of "never blocked" used by the
responsiveness test and ``benchmarks/bench_gui.py``.

:class:`GapMeter`: a precise QTimer of ``interval_ms`` in the GUI thread records the gap before
each tick; a gap much longer than the interval is a stall (a paint, a slot or the scheduler
kept the loop away). :func:`measure_run` starts a run in a window, lets it run, and reports
the gaps from the start command on, the display's frames/s and the engine's load.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from PySide6.QtCore import QEventLoop, QObject, Qt, QTimer


class GapMeter(QObject):
    """Records (time of the tick, gap before it) in s, monotonic clock, between
    :meth:`start` and :meth:`stop`. Make it in the GUI thread."""

    def __init__(self, interval_ms: int = 5, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.interval_s = interval_ms / 1000.0
        self.gaps: list[tuple[float, float]] = []
        self._last: float | None = None
        self.timer = QTimer(self)
        self.timer.setTimerType(Qt.TimerType.PreciseTimer)
        self.timer.setInterval(interval_ms)
        self.timer.timeout.connect(self._tick)

    def start(self) -> None:
        """Start recording (keeps what was recorded before)."""
        self._last = time.monotonic()
        self.timer.start()

    def stop(self) -> None:
        """Stop recording."""
        self.timer.stop()
        self._last = None

    def _tick(self) -> None:
        now = time.monotonic()
        if self._last is not None:
            self.gaps.append((now, now - self._last))
        self._last = now

    def gaps_since(self, since: float = 0.0) -> np.ndarray:
        """The gaps (s) of the ticks at or after monotonic time ``since``."""
        return np.array([g for t, g in self.gaps if t >= since], dtype=np.float64)

    def max_gap(self, since: float = 0.0) -> float:
        """The largest gap (s) since ``since`` (0 if none)."""
        g = self.gaps_since(since)
        return float(g.max()) if g.size else 0.0

    def summary(self, since: float = 0.0, stall_s: float = 0.050) -> dict[str, float]:
        """p50, p99 and the largest gap (ms), the ticks and how many came after a gap over
        ``stall_s`` (s), from ``since`` on."""
        g = self.gaps_since(since)
        if g.size == 0:
            return {"p50_ms": 0.0, "p99_ms": 0.0, "max_ms": 0.0, "ticks": 0, "stalls": 0}
        return {
            "p50_ms": 1e3 * float(np.median(g)),
            "p99_ms": 1e3 * float(np.quantile(g, 0.99)),
            "max_ms": 1e3 * float(g.max()),
            "ticks": int(g.size),
            "stalls": int(np.sum(g > stall_s)),
        }


def wait_in_event_loop(seconds: float, until: Callable[[], bool] | None = None) -> bool:
    """Run the GUI thread's event loop for at most ``seconds`` (s), or until ``until()`` is
    true (checked every 10 ms); returns ``until()`` (True without one). Not a busy loop: a
    local QEventLoop sleeps between timer ticks."""
    deadline = time.monotonic() + seconds
    while True:
        if until is not None and until():
            return True
        left = deadline - time.monotonic()
        if left <= 0:
            return until is None
        loop = QEventLoop()
        QTimer.singleShot(max(1, int(1000 * min(left, 0.010 if until is not None else left))), loop.quit)
        loop.exec()


def measure_run(win: Any, seconds: float = 8.0, ready_timeout_s: float = 60.0) -> dict[str, Any]:
    """Start a run in ``win`` (a shown :class:`~angvel.gui.main_window.MainWindow`) once its engine is
    ready, let it run ``seconds`` (s), stop it, and report: ``start_up_s`` (start command to
    running), ``fps`` (trace redraws per second while running), ``gaps`` (:meth:`GapMeter.summary`
    from the start command on), ``worst`` (the five largest gaps: (s after the command, ms)),
    ``samples_per_s``, ``bursts_per_s``, ``acceptance``, ``lost_samples``, ``gc_collections`` and ``gc_max_ms`` (the garbage
    collector's runs in this process and the longest, ms). Raises RuntimeError if
    the engine is not ready, the run does not start, or it does not stop."""
    if not wait_in_event_loop(ready_timeout_s, lambda: win.engine.ready):
        raise RuntimeError(f"the engine was not ready within {ready_timeout_s:g} s")
    wait_in_event_loop(0.3)
    pauses: list[tuple[float, int]] = []  # the garbage collector's (duration s, generation)
    began: list[float] = []

    def on_gc(phase: str, info: dict) -> None:
        if phase == "start":
            began.append(time.perf_counter())
        elif began:
            pauses.append((time.perf_counter() - began.pop(), int(info.get("generation", -1))))

    gc.callbacks.append(on_gc)
    meter = GapMeter()
    meter.start()
    t_cmd = time.monotonic()
    win.start()
    if not wait_in_event_loop(60.0, lambda: win.run_state in ("running", "failed")) or win.run_state != "running":
        raise RuntimeError(f"the run did not start: {win.last_error}")
    t_run = time.monotonic()
    f0 = win.frames
    wait_in_event_loop(seconds)
    t_end = time.monotonic()
    frames = win.frames - f0
    st = win.stats.last_status
    meter.stop()
    gc.callbacks.remove(on_gc)
    win.stop()
    if not wait_in_event_loop(30.0, lambda: win.run_state in ("stopped", "failed")):
        raise RuntimeError("the run did not stop within 30 s")
    elapsed = max(float(st["elapsed_s"]), 1e-9)
    worst = sorted(meter.gaps, key=lambda g: -g[1])[:5]
    return {
        "start_up_s": t_run - t_cmd,
        "fps": frames / (t_end - t_run),
        "gaps": meter.summary(since=t_cmd),
        "gaps_running": meter.summary(since=t_run),
        "worst": [(t - t_cmd, 1e3 * g) for t, g in worst],
        "samples_per_s": st["daq"]["samples"] / elapsed,
        "bursts_per_s": st["processing"]["bursts"] / elapsed,
        "acceptance": st["processing"]["acceptance"],
        "lost_samples": st["lost_samples"],
        "gc_collections": len(pauses),
        "gc_max_ms": 1e3 * max((d for d, _ in pauses), default=0.0),
    }
