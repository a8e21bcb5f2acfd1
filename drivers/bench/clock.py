"""The one clock of the virtual bench, with its 60 Hz VSYNC tick."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from angvel.drivers.bench.timing import VSYNC_HZ
from angvel.instrument.checks import positive_float


class BenchClock:
    """Simulated time shared by every device of the bench, with a 60 Hz VSYNC tick.

    paced: simulated time is wall-clock time since the clock was made (real time), instead of
    running free. ``sleep``/``advance`` move time forward and call the tick handler at every
    VSYNC crossed (k-th VSYNC at k/tick_hz s), with ``now()`` equal to that VSYNC's time while
    it runs; a paced clock first catches up with the wall clock (ticks that fell due while
    the host computed are handled then, each at its own time). Implements the
    :class:`angvel.drivers.dmd.clock.Clock` protocol. Thread-safe.
    """

    def __init__(self, paced: bool = False, tick_hz: float = VSYNC_HZ) -> None:
        self.paced = bool(paced)
        self.tick_hz = positive_float("tick_hz", tick_hz)
        self._t = 0.0
        self._next_tick = 0
        self._handler: Callable[[int, float], None] | None = None
        self._lock = threading.RLock()
        self._in_tick = False
        self._wall0 = time.monotonic()

    def set_tick_handler(self, handler: Callable[[int, float], None] | None) -> None:
        """Call ``handler(k, t)`` at each VSYNC from now on."""
        with self._lock:
            self._handler = handler

    def now(self) -> float:
        """Simulated time, s."""
        with self._lock:
            if self.paced and not self._in_tick:
                self._run_to(time.monotonic() - self._wall0, pace=False)
            return self._t

    def tick_time(self, k: int) -> float:
        """Time of VSYNC ``k``, s."""
        return k / self.tick_hz

    @property
    def next_tick(self) -> int:
        """Index of the next VSYNC to come."""
        return self._next_tick

    def sleep(self, seconds: float) -> None:
        """Advance simulated time by ``seconds`` (negative: 0), ticking on the way; a paced
        clock waits that long in real time."""
        with self._lock:
            start = self.now()
            self._run_to(start + max(0.0, float(seconds)), pace=self.paced)

    advance = sleep

    def _run_to(self, target: float, pace: bool) -> None:
        while self.tick_time(self._next_tick) <= target:
            k = self._next_tick
            self._next_tick += 1
            self._t = max(self._t, self.tick_time(k))
            if pace:
                self._pace()
            if self._handler is not None:
                self._in_tick = True
                try:
                    self._handler(k, self._t)
                finally:
                    self._in_tick = False
        self._t = max(self._t, target)
        if pace:
            self._pace()

    def _pace(self) -> None:
        time.sleep(max(0.0, self._wall0 + self._t - time.monotonic()))
