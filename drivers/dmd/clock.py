"""Time sources for the DMD driver and its emulator.

The driver waits (between configuration steps, while polling validation) and the emulator
has time-dependent behaviour (validation busy time, wake from standby). Both take a clock
object so that tests can run the real driver code against the emulator without real waits:
a :class:`ManualClock` shared by both makes every wait instantaneous and deterministic.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    """Something that tells the time (s, monotonic) and can wait (s)."""

    def now(self) -> float:
        """Current time, s (monotonic, arbitrary origin)."""

    def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` (s ≥ 0)."""


class MonotonicClock:
    """The real clock: :func:`time.monotonic` and :func:`time.sleep`."""

    def now(self) -> float:
        """Current monotonic time, s."""
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        """Block for ``seconds`` s (negative values wait 0)."""
        time.sleep(max(0.0, seconds))


class ManualClock:
    """A simulated clock: ``sleep`` advances ``now`` at once. Thread-safe.

    start: initial time, s.
    """

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)
        self._lock = threading.Lock()

    def now(self) -> float:
        """Current simulated time, s."""
        with self._lock:
            return self._t

    def sleep(self, seconds: float) -> None:
        """Advance simulated time by ``seconds`` s (negative values advance 0)."""
        with self._lock:
            self._t += max(0.0, float(seconds))

    advance = sleep
