"""The abstract DAQ driver: a state machine around six ``_do_*`` hooks, and the data it hands out.

A DAQ samples one analog input (the photodetector) continuously and hands the host blocks of
samples in volts, each tagged with the 64-bit index of its first sample. The index counts
samples since :meth:`DaqDriver.start`; a gap in it is a *lost range* that is reported exactly,
never hidden.

States and the calls that move between them::

    closed --open()--> open --configure()--> configured --start()--> running
       ^                 ^                       ^  \\--configure()--/    |
       |                 |                       +------ stop() ---------+
       +--- close() from any state        any I/O failure --> failed --reconnect()--> (back)

Public methods check their arguments and the state, then call one hook. A hook raises only
:mod:`angvel.drivers.daq.errors` types; a :class:`~angvel.drivers.daq.errors.DaqLinkError` moves the driver
to ``failed``. The error is raised to the caller, who decides whether it ends the run; the
driver logs it in one INFO line (its message) and its stack only at DEBUG. A driver is used
from one thread (the acquisition thread); it is not thread-safe. Index bookkeeping (gaps,
resumption after a reconnect) lives here, once, so every driver reports lost samples the
same way.
"""

from __future__ import annotations

import logging
import math
import time
from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass, field
from enum import StrEnum
from types import TracebackType
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from angvel.drivers.daq.errors import (
    DaqConfigError,
    DaqDisconnectedError,
    DaqError,
    DaqIdentityError,
    DaqLinkError,
    DaqProtocolError,
    DaqStateError,
)
from angvel.instrument.checks import finite_float, integer, positive_float
from angvel.instrument.errors import ParameterError

log = logging.getLogger(__name__)

#: Lost ranges kept in :attr:`DaqStreamStats.recent_lost` (older ones are only counted).
RECENT_LOST_RANGES = 1024


class DaqState(StrEnum):
    """Where a driver is in its life (see the module docstring for the transitions)."""

    CLOSED = "closed"
    OPEN = "open"
    CONFIGURED = "configured"
    RUNNING = "running"
    FAILED = "failed"


@dataclass(frozen=True)
class DaqIdentity:
    """Who the device says it is. All fields are text as reported by the device or vendor driver;
    ``port`` is where it was opened (serial URL, USB bus/address, NI device name)."""

    vendor: str
    model: str
    serial_number: str
    firmware: str
    port: str

    def __str__(self) -> str:
        return f"{self.vendor} {self.model} s/n {self.serial_number} (fw {self.firmware}) at {self.port}"


@dataclass(frozen=True)
class DaqConstraints:
    """What the device can do. Rates in Hz (inclusive bounds); ``ranges_v`` are the offered
    bipolar input ranges ±V; ``channels`` the analog input numbers."""

    min_rate_hz: float
    max_rate_hz: float
    ranges_v: tuple[float, ...]
    channels: tuple[int, ...]

    def check(self, config: DaqConfig, device: str = "the device") -> None:
        """Raise :class:`DaqConfigError` naming the value if ``config`` asks for more than this."""
        if not self.min_rate_hz <= config.rate_hz <= self.max_rate_hz:
            raise DaqConfigError(
                f"sample rate {config.rate_hz:.12g} Hz is outside what {device} can do "
                f"({self.min_rate_hz:.12g} to {self.max_rate_hz:.12g} Hz)"
            )
        if not any(math.isclose(config.range_v, r, rel_tol=1e-9) for r in self.ranges_v):
            offered = ", ".join(f"±{r:g}" for r in self.ranges_v)
            raise DaqConfigError(
                f"input range ±{config.range_v:g} V is not offered by {device} (offered: {offered} V)"
            )
        if config.channel not in self.channels:
            raise DaqConfigError(
                f"channel {config.channel} does not exist on {device} "
                f"(channels {self.channels[0]}..{self.channels[-1]})"
            )


@dataclass(frozen=True)
class DaqConfig:
    """An acquisition setting: sample rate (Hz), bipolar input range ±``range_v`` (V), channel."""

    rate_hz: float
    range_v: float
    channel: int = 0


@dataclass(frozen=True)
class LostRange:
    """Samples ``[start, stop)`` (run sample indices) that never reached the host, and why."""

    start: int
    stop: int
    reason: str

    @property
    def n_samples(self) -> int:
        """Number of samples lost."""
        return self.stop - self.start


@dataclass(frozen=True)
class DaqBlock:
    """Consecutive samples of one run.

    first_index: run sample index of ``samples[0]`` (64-bit, counts from 0 at ``start()``);
    samples: float64 volts; timestamp: host clock (``time.time()``, s since the epoch) when the
    block was received; lost: ranges lost immediately before this block (they end at
    ``first_index``); resumed: first block after a reconnect — the device restarted its
    counter, so the time between the previous block and this one is not known to the sample
    (use ``timestamp``).
    """

    first_index: int
    samples: np.ndarray
    timestamp: float
    lost: tuple[LostRange, ...] = ()
    resumed: bool = False

    @property
    def stop_index(self) -> int:
        """Index one past the last sample of the block."""
        return self.first_index + int(self.samples.size)


@dataclass(frozen=True)
class RawBlock:
    """What a driver's ``_do_read`` hook returns: samples (float64 V) whose first sample has
    index ``device_index`` in the device's own counter (0 at the device's start), and the host
    time it arrived (``time.time()``)."""

    device_index: int
    samples: np.ndarray
    timestamp: float


@dataclass
class DaqStreamStats:
    """Counters of the current run: blocks and samples received, samples lost (every gap),
    reconnects, samples the device acquired after the last block read and before it stopped
    (``discarded_at_stop``, when the device reports its count); the last
    :data:`RECENT_LOST_RANGES` lost ranges."""

    blocks: int = 0
    received_samples: int = 0
    lost_samples: int = 0
    reconnects: int = 0
    discarded_at_stop: int = 0
    recent_lost: deque[LostRange] = field(default_factory=lambda: deque(maxlen=RECENT_LOST_RANGES))

    def record_loss(self, lost: LostRange) -> None:
        """Count a lost range."""
        self.lost_samples += lost.n_samples
        self.recent_lost.append(lost)


class DaqDriver(ABC):
    """Abstract DAQ driver; subclasses implement the ``_do_*`` hooks and set :attr:`name`.

    Use as a context manager (``with driver:`` opens and closes) or call :meth:`open` and
    :meth:`close`. Not thread-safe: call it from one thread.
    """

    #: Short name a rig configuration uses for this driver (the key in the registry).
    name: ClassVar[str] = ""

    def __init__(self) -> None:
        self._state = DaqState.CLOSED
        self._failed_from: DaqState | None = None
        self._last_error: BaseException | None = None
        self._identity: DaqIdentity | None = None
        self._constraints: DaqConstraints | None = None
        self._config: DaqConfig | None = None
        self._stats = DaqStreamStats()
        self._next_index = 0  # run index of the next sample expected
        self._index_offset = 0  # run index = device index + offset
        self._resume_pending = False

    @classmethod
    def table_option(cls, key: str, table: Mapping[str, Any], name: str) -> Any:
        """The constructor value for option ``key`` given as a TOML table in a rig config
        (``name``: the table's full key, for messages). Drivers that take structured options
        override this; the base takes none and raises ParameterError."""
        raise ParameterError(f"{name}: DAQ driver {cls.name!r} takes no table for option {key!r}")

    # -- what the driver knows -----------------------------------------------------------

    @property
    def state(self) -> DaqState:
        """The current :class:`DaqState`."""
        return self._state

    @property
    def identity(self) -> DaqIdentity:
        """The open device's identity. Raises DaqStateError when closed."""
        if self._identity is None:
            raise DaqStateError(f"{self._label()}: identity is known only once open")
        return self._identity

    @property
    def constraints(self) -> DaqConstraints:
        """What the open device can do. Raises DaqStateError when closed."""
        if self._constraints is None:
            raise DaqStateError(f"{self._label()}: constraints are known only once open")
        return self._constraints

    @property
    def config(self) -> DaqConfig | None:
        """The configuration in force (as the device reported it), or None before configure."""
        return self._config

    @property
    def stats(self) -> DaqStreamStats:
        """Counters of the current (or last) run."""
        return self._stats

    @property
    def last_error(self) -> BaseException | None:
        """The error that moved the driver to ``failed`` (None if it never failed)."""
        return self._last_error

    @property
    def next_index(self) -> int:
        """Run index of the next sample the driver expects."""
        return self._next_index

    # -- public template methods ---------------------------------------------------------

    def open(self) -> DaqIdentity:
        """Connect to the device and learn its identity and constraints (state closed → open).

        Raises DaqPortError / DaqPortBusyError if the port cannot be opened, DaqIdentityError if
        the device does not speak the protocol, DaqRuntimeMissingError if a vendor package is
        absent, DaqStateError if not closed.
        """
        self._require({DaqState.CLOSED}, "open")
        try:
            identity, constraints = self._do_open()
        except BaseException:
            self._close_quietly()
            raise
        self._identity, self._constraints = identity, constraints
        self._config = None
        self._move(DaqState.OPEN)
        log.info("%s: opened %s", self._label(), identity)
        return identity

    def close(self) -> None:
        """Stop a running acquisition (best effort) and release the device; idempotent."""
        if self._state == DaqState.CLOSED:
            return
        if self._state == DaqState.RUNNING:
            try:
                self._do_stop()
            except DaqError as exc:  # closing anyway
                log.warning("%s: stop before close failed: %s", self._label(), exc)
        self._close_quietly()
        self._identity = None
        self._constraints = None
        self._move(DaqState.CLOSED)

    def configure(self, rate_hz: float, range_v: float, channel: int = 0) -> DaqConfig:
        """Set sample rate (Hz), input range ±``range_v`` (V) and channel; returns what the
        device set (open or configured → configured).

        Raises ParameterError for a non-number, DaqConfigError naming a value the device cannot
        do, DaqStateError when running, closed or failed.
        """
        self._require({DaqState.OPEN, DaqState.CONFIGURED}, "configure")
        wanted = DaqConfig(
            rate_hz=positive_float("rate_hz", rate_hz),
            range_v=positive_float("range_v", range_v),
            channel=integer("channel", channel),
        )
        self.constraints.check(wanted, device=self._device_name())
        actual = self._call(self._do_configure, wanted)
        if not math.isclose(actual.rate_hz, wanted.rate_hz, rel_tol=1e-9):
            log.warning(
                "%s: asked for %g Hz, the device samples at %g Hz",
                self._label(),
                wanted.rate_hz,
                actual.rate_hz,
            )
        self._config = actual
        self._move(DaqState.CONFIGURED)
        return actual

    def start(self) -> None:
        """Start continuous acquisition; the run's sample index starts at 0 (configured → running).

        Raises DaqStateError if not configured, DaqLinkError subclasses on I/O failure.
        """
        self._require({DaqState.CONFIGURED}, "start")
        self._stats = DaqStreamStats()
        self._next_index = 0
        self._index_offset = 0
        self._resume_pending = False
        self._call(self._do_start)
        self._move(DaqState.RUNNING)

    def read(self, timeout_s: float = 1.0) -> DaqBlock | None:
        """The next block of samples, waiting at most ``timeout_s`` seconds; None if none came.

        Lost samples before the block are in ``block.lost`` (and in :attr:`stats`). Raises
        DaqStateError if not running, DaqDisconnectedError / DaqProtocolError on link failure.
        """
        self._require({DaqState.RUNNING}, "read")
        timeout = positive_float("timeout_s", timeout_s)
        raw = self._call(self._do_read, timeout)
        if raw is None:
            return None
        return self._account(raw)

    def stop(self) -> None:
        """Stop acquisition (running → configured). The run ends with the last block read;
        samples the device acquired after it (still in transit when stop was asked) are not
        part of the run and are only counted, in ``stats.discarded_at_stop``."""
        self._require({DaqState.RUNNING}, "stop")
        device_count = self._call(self._do_stop)
        if device_count is not None:
            self._stats.discarded_at_stop = max(0, device_count + self._index_offset - self._next_index)
        self._move(DaqState.CONFIGURED)

    def reconnect(
        self,
        attempts: int = 10,
        first_delay_s: float = 0.1,
        max_delay_s: float = 2.0,
    ) -> int:
        """Close the link and open it again, re-applying the configuration and restarting the
        run if it was running; waits ``first_delay_s`` after a failed attempt, doubling up to
        ``max_delay_s``. Returns the attempt number that succeeded.

        After a successful reconnect of a running driver, run indices continue from
        :attr:`next_index` and the next block has ``resumed=True``. Raises DaqDisconnectedError
        when every attempt failed, DaqIdentityError if a different device answered,
        DaqStateError when closed.
        """
        if self._state == DaqState.CLOSED:
            raise DaqStateError(f"{self._label()}: reconnect needs an opened driver; call open()")
        n_attempts = integer("attempts", attempts)
        if n_attempts < 1:
            raise DaqConfigError(f"attempts must be >= 1, got {attempts!r}")
        delay = positive_float("first_delay_s", first_delay_s)
        max_delay = max(delay, positive_float("max_delay_s", max_delay_s))
        target = self._failed_from if self._state == DaqState.FAILED else self._state
        assert target is not None
        previous = self._identity
        self._close_quietly()
        last: BaseException | None = None
        for attempt in range(1, n_attempts + 1):
            if attempt > 1:
                time.sleep(delay)
                delay = min(2.0 * delay, max_delay)
            try:
                identity, constraints = self._do_open()
            except DaqLinkError as exc:
                last = exc
                self._close_quietly()
                log.info("%s: reconnect attempt %d failed: %s", self._label(), attempt, exc)
                continue
            except DaqError as exc:
                self._close_quietly()
                self._fail(exc)
                raise
            if previous is not None and (identity.model, identity.serial_number) != (
                previous.model,
                previous.serial_number,
            ):
                self._close_quietly()
                err = DaqIdentityError(
                    f"{self._label()}: reconnected to a different device ({identity}), "
                    f"expected {previous.model} s/n {previous.serial_number}"
                )
                self._fail(err)
                raise err
            self._identity, self._constraints = identity, constraints
            try:
                if target in (DaqState.CONFIGURED, DaqState.RUNNING) and self._config is not None:
                    constraints.check(self._config, device=self._device_name())
                    self._config = self._do_configure(self._config)
                if target == DaqState.RUNNING:
                    self._do_start()
            except DaqLinkError as exc:
                last = exc
                self._close_quietly()
                log.info("%s: reconnect attempt %d failed: %s", self._label(), attempt, exc)
                continue
            except DaqError as exc:
                self._close_quietly()
                self._fail(exc)
                raise
            if target == DaqState.RUNNING:
                self._index_offset = self._next_index
                self._resume_pending = True
                self._stats.reconnects += 1
            self._move(target)
            log.info("%s: reconnected on attempt %d", self._label(), attempt)
            return attempt
        err = DaqDisconnectedError(f"{self._label()}: reconnect failed after {n_attempts} attempts: {last}")
        self._failed_from = target
        self._fail(err)
        raise err from last

    def __enter__(self) -> DaqDriver:
        self.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self._label()} {self._state.value}>"

    # -- hooks ---------------------------------------------------------------------------

    @abstractmethod
    def _do_open(self) -> tuple[DaqIdentity, DaqConstraints]:
        """Open the link, identify the device, query its constraints."""

    @abstractmethod
    def _do_close(self) -> None:
        """Release the link; must not raise (called after failures too)."""

    @abstractmethod
    def _do_configure(self, config: DaqConfig) -> DaqConfig:
        """Apply a checked configuration; return what the device actually set."""

    @abstractmethod
    def _do_start(self) -> None:
        """Start continuous acquisition; the device's sample counter restarts at 0."""

    @abstractmethod
    def _do_read(self, timeout_s: float) -> RawBlock | None:
        """Wait at most ``timeout_s`` for the next samples; None on timeout."""

    @abstractmethod
    def _do_stop(self) -> int | None:
        """Stop acquisition; return the number of samples the device acquired in this start
        (its counter at stop) if it knows, else None."""

    def _describe_port(self) -> str:
        """Where the driver connects (for messages); subclasses override."""
        return "?"

    # -- machinery -----------------------------------------------------------------------

    def _label(self) -> str:
        return f"{self.name or type(self).__name__}[{self._describe_port()}]"

    def _device_name(self) -> str:
        if self._identity is not None:
            return f"{self._identity.model} at {self._identity.port}"
        return self._label()

    def _move(self, state: DaqState) -> None:
        if state != self._state:
            log.debug("%s: %s -> %s", self._label(), self._state.value, state.value)
        self._state = state

    def _require(self, allowed: set[DaqState], action: str) -> None:
        if self._state in allowed:
            return
        names = " or ".join(sorted(s.value for s in allowed))
        msg = f"{self._label()}: {action}() needs state {names}, the driver is {self._state.value}"
        if self._state == DaqState.FAILED:
            raise DaqStateError(
                f"{msg} ({self._last_error}); call reconnect() or close()"
            ) from self._last_error
        raise DaqStateError(msg)

    def _fail(self, exc: BaseException) -> None:
        # The error is raised to the caller, who decides whether it is an event (a reconnect)
        # or the end of the run: one line here, the stack only at DEBUG.
        if self._state != DaqState.FAILED:
            self._failed_from = self._state
        self._last_error = exc
        self._move(DaqState.FAILED)
        log.info("%s: failed: %s", self._label(), exc)
        log.debug("%s: the failure's stack", self._label(), exc_info=exc)

    def _call(self, hook: Any, *args: Any) -> Any:
        try:
            return hook(*args)
        except DaqLinkError as exc:
            self._fail(exc)
            raise

    def _close_quietly(self) -> None:
        try:
            self._do_close()
        except Exception as exc:  # _do_close must not raise; never let cleanup mask the cause
            log.warning("%s: error while closing: %s", self._label(), exc)

    def _account(self, raw: RawBlock) -> DaqBlock:
        samples = raw.samples
        if samples.dtype != np.float64 or samples.ndim != 1:
            raise TypeError(f"{type(self).__name__}._do_read must return 1-D float64 samples")
        first = int(raw.device_index) + self._index_offset
        lost: tuple[LostRange, ...] = ()
        if first > self._next_index:
            gap = LostRange(self._next_index, first, "gap in the device's sample counter")
            self._stats.record_loss(gap)
            lost = (gap,)
            log.warning("%s: lost samples %d..%d", self._label(), gap.start, gap.stop)
        elif first < self._next_index:
            err = DaqProtocolError(
                f"{self._label()}: sample counter went back from {self._next_index - self._index_offset} "
                f"to {raw.device_index} without a restart"
            )
            self._fail(err)
            raise err
        self._next_index = first + int(samples.size)
        self._stats.blocks += 1
        self._stats.received_samples += int(samples.size)
        resumed, self._resume_pending = self._resume_pending, False
        return DaqBlock(first, samples, finite_float("timestamp", raw.timestamp), lost, resumed)
