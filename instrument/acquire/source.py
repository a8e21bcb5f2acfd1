"""The acquisition thread: a DAQ driver (``angvel.drivers.daq``) feeding the ring buffer.

The driver is used from this one thread only (its contract): it is opened, configured,
started, read, stopped and closed here. Each block goes into the ring at its run index;
samples the driver reports lost before a block are written as a NaN gap with the driver's
reason, so indices stay aligned with the device's counter. A link failure (cable pulled,
device reset) is retried with :meth:`DaqDriver.reconnect` (bounded attempts with backoff),
logged as one WARNING line with the error's message (the stack only at DEBUG) and one INFO
line when the link is back; if the reconnect fails the source is ``failed`` (one ERROR line)
and the ring is closed — the session then stops.

For benchmarks, ``throttle_hz`` paces reads from a free-running simulated device (which
sends as fast as the host reads) to a chosen sample rate, with blocking waits.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field

from angvel.drivers.daq import DaqDriver, DaqState
from angvel.drivers.daq.errors import DaqError, DaqLinkError
from angvel.instrument.acquire.errors import SessionError
from angvel.instrument.acquire.ring import RingBuffer
from angvel.instrument.acquire.state import FINAL_STATES, RunState, StateMachine
from angvel.instrument.checks import positive_float
from angvel.instrument.errors import AngvelError

log = logging.getLogger(__name__)

#: How long an opened DAQ waits for start() before it is closed again (s).
START_WAIT_S = 600.0
#: Reason written for a gap reported by the driver.
REASON_DAQ_GAP = "lost by the DAQ"


@dataclass(frozen=True)
class DaqSettings:
    """Acquisition settings: sample rate (Hz), input range ±``range_v`` (V), analog channel."""

    rate_hz: float = 100_000.0
    range_v: float = 10.0
    channel: int = 0


@dataclass(frozen=True)
class ReconnectPolicy:
    """How a lost link is retried: attempts per failure, first delay and longest delay (s);
    at most ``max_reconnects`` successful reconnects per run."""

    attempts: int = 10
    first_delay_s: float = 0.1
    max_delay_s: float = 2.0
    max_reconnects: int = 100


@dataclass
class SourceStats:
    """Counters of the acquisition: blocks and samples written to the ring, samples the DAQ
    lost (gaps), reconnects, and the run index of the first block after each reconnect."""

    blocks: int = 0
    samples: int = 0
    lost_samples: int = 0
    gaps: int = 0
    reconnects: int = 0
    resumed_at: list[int] = field(default_factory=list)


class DaqSource:
    """Runs ``driver`` in its own thread and writes what it reads into ``ring``.

    settings: rate, range, channel; read_timeout_s: longest blocking read (bounds how fast a
    stop is noticed); max_samples: end the run after exactly this many samples (None: until
    :meth:`stop`); throttle_hz: pace reads (benchmarks); reconnect: what to do on link failure.
    """

    def __init__(
        self,
        driver: DaqDriver,
        ring: RingBuffer,
        settings: DaqSettings,
        *,
        read_timeout_s: float = 0.2,
        max_samples: int | None = None,
        throttle_hz: float | None = None,
        reconnect: ReconnectPolicy | None = None,
    ) -> None:
        self.driver = driver
        self.ring = ring
        self.settings = settings
        self.read_timeout_s = positive_float("read_timeout_s", read_timeout_s)
        self.max_samples = max_samples
        self.throttle_hz = None if throttle_hz is None else positive_float("throttle_hz", throttle_hz)
        self.reconnect_policy = reconnect or ReconnectPolicy()
        self.sm = StateMachine("DAQ source")
        self.stats = SourceStats()
        self.error: BaseException | None = None
        self.identity: str = ""
        self.config = None
        self.sample_float32 = False
        self.started_monotonic: float | None = None
        self.started_unix: float | None = None
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._go = threading.Event()
        self._rate_window: deque[tuple[float, int]] = deque(maxlen=64)
        self._thread: threading.Thread | None = None

    @property
    def state(self) -> RunState:
        """The source's :class:`RunState`."""
        return self.sm.state

    @property
    def fs(self) -> float:
        """The sample rate the device runs at (Hz), known once started."""
        if self.config is None:
            return float(self.settings.rate_hz)
        return float(self.config.rate_hz)

    def achieved_rate_hz(self) -> float:
        """Samples per second written over the last few seconds (0 before two blocks)."""
        w = list(self._rate_window)
        if len(w) < 2 or w[-1][0] <= w[0][0]:
            return 0.0
        return (w[-1][1] - w[0][1]) / (w[-1][0] - w[0][0])

    def open(self, timeout_s: float = 30.0) -> None:
        """Start the thread, which opens and configures the DAQ (not yet acquiring). Returns
        once it is configured. Raises SessionError (with the driver's error as cause) if the
        device cannot be opened or configured, or did not answer within ``timeout_s``."""
        self.sm.move(RunState.STARTING)
        self._thread = threading.Thread(target=self._run, name="angvel-daq", daemon=True)
        self._thread.start()
        if not self._ready.wait(positive_float("timeout_s", timeout_s)):
            self._stop.set()
            self._go.set()
            raise SessionError(f"DAQ did not open within {timeout_s:g} s")
        if self.error is not None:
            self._thread.join(5.0)
            raise SessionError(f"DAQ could not be opened: {self.error}") from self.error

    def start(self) -> None:
        """Start acquiring (after :meth:`open`): sample index 0 is the first sample the DAQ delivers."""
        self.sm.require({RunState.STARTING}, "start")
        self._go.set()

    def stop(self, timeout_s: float = 2.0) -> bool:
        """Stop acquiring, stop and close the driver, close the ring. Returns True if the
        thread ended within ``timeout_s`` (s)."""
        self._stop.set()
        self._go.set()
        if self._thread is None:
            self.sm.move_if({RunState.IDLE}, RunState.STOPPED)
            self.ring.close()
            return True
        self._thread.join(positive_float("timeout_s", timeout_s))
        return not self._thread.is_alive()

    def join(self, timeout_s: float) -> bool:
        """Wait for the thread to end (it ends by itself after ``max_samples``). True if it did."""
        if self._thread is None:
            return True
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    # -- the thread ---------------------------------------------------------------------------

    def _run(self) -> None:
        drv = self.driver
        try:
            try:
                identity = drv.open()
                self.identity = str(identity)
                s = self.settings
                self.config = drv.configure(s.rate_hz, s.range_v, s.channel)
                self.sample_float32 = _delivers_float32(drv)
            except BaseException as exc:
                self.error = exc
                return
            finally:
                self._ready.set()
            if not self._go.wait(START_WAIT_S) or self._stop.is_set():  # set by start() or stop()
                self.sm.move_if({RunState.STARTING}, RunState.STOPPING)
                return
            drv.start()
            self.started_monotonic = time.monotonic()
            self.started_unix = time.time()
            self.sm.move(RunState.RUNNING)
            self._acquire()
            if self.sm.state is RunState.RUNNING:
                self.sm.move(RunState.STOPPING)
        except BaseException as exc:
            self._fail(exc)
        finally:
            self._close_driver()
            self.ring.close()
            if self.sm.state is RunState.STOPPING:
                self.sm.move(RunState.STOPPED)
            elif self.sm.state not in FINAL_STATES:
                self.sm.move(RunState.FAILED if self.error is not None else RunState.STOPPED)

    def _acquire(self) -> None:
        drv = self.driver
        limit = self.max_samples
        t0 = time.monotonic()
        while not self._stop.is_set():
            if self.throttle_hz is not None:
                due = t0 + self.ring.head / self.throttle_hz
                wait = due - time.monotonic()
                if wait > 0 and self._stop.wait(wait):
                    break
            try:
                block = drv.read(self.read_timeout_s)
            except DaqLinkError as exc:
                if not self._reconnect(exc):
                    return
                continue
            if block is None:
                continue
            now = time.monotonic()
            if block.resumed:
                self.stats.resumed_at.append(block.first_index)
            if block.first_index > self.ring.head:
                cut = block.first_index if limit is None else min(block.first_index, limit)
                reason = "; ".join(sorted({lr.reason for lr in block.lost})) or REASON_DAQ_GAP
                gap = self.ring.write_gap(cut, f"{REASON_DAQ_GAP}: {reason}", arrival=now)
                if gap is not None:
                    self.stats.gaps += 1
                    self.stats.lost_samples += gap.n_samples
            samples = block.samples
            if limit is not None:
                samples = samples[: max(0, limit - block.first_index)]
            if samples.size and block.first_index == self.ring.head:
                self.ring.write(samples, block.first_index, arrival=now)
                self.stats.blocks += 1
                self.stats.samples += int(samples.size)
            self._rate_window.append((now, self.ring.head))
            if limit is not None and self.ring.head >= limit:
                return

    def _reconnect(self, exc: DaqLinkError) -> bool:
        p = self.reconnect_policy
        if self.stats.reconnects >= p.max_reconnects:
            self._fail(SessionError(f"DAQ link failed again after {p.max_reconnects} reconnects: {exc}"))
            return False
        log.warning("DAQ link lost at sample %d: %s; reconnecting", self.driver.next_index, exc)
        t0 = time.monotonic()
        try:
            attempt = self.driver.reconnect(p.attempts, p.first_delay_s, p.max_delay_s)
        except DaqError as exc2:
            self._fail(SessionError(f"DAQ link failed and could not be reconnected: {exc2}"))
            return False
        self.stats.reconnects += 1
        log.info("DAQ reconnected on attempt %d after %.1f s; run indices continue at %d",
                 attempt, time.monotonic() - t0, self.driver.next_index)
        return True

    def _fail(self, exc: BaseException) -> None:
        if self.error is None:
            self.error = exc
        # angvel's own errors say what happened in their message; anything else is a bug whose
        # stack is wanted
        expected = isinstance(exc, AngvelError)
        log.error("DAQ source failed: %s", exc, exc_info=None if expected else exc)
        if expected:
            log.debug("DAQ source failure's stack", exc_info=exc)
        if self.sm.state not in FINAL_STATES:
            self.sm.move(RunState.FAILED)

    def _close_driver(self) -> None:
        drv = self.driver
        try:
            if drv.state is DaqState.RUNNING:
                drv.stop()
        except DaqError as exc:
            log.warning("DAQ stop failed: %s", exc)
        try:
            drv.close()
        except Exception as exc:  # closing anyway
            log.warning("DAQ close failed: %s", exc)


def _delivers_float32(driver: DaqDriver) -> bool:
    """True when the driver's samples are float32 values widened to float64 (the protocol's
    F32 format), so a recording can store them as float32 without losing a bit.

    Adapter: the DAQ base class does not say how its samples were encoded; the framed
    (serial / USB) drivers expose ``sample_format``.
    """
    fmt = getattr(driver, "sample_format", None)
    return getattr(fmt, "name", "") == "F32"
