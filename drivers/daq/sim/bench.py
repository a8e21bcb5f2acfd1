"""The bench DAQ (registry name ``"bench"``): a DAQ driver that samples a simulated
photodetector on a simulated clock — the virtual bench's (:mod:`angvel.drivers.bench`), or,
made by the DAQ registry, a dark photodetector of its own.

It samples anything that is a :class:`BenchSignal` (a clock, the host time of the clock's
zero, and the detector's volts at given times), so this module needs nothing of the bench:
the bench builds on the DAQ kind, never the other way round.
"""

from __future__ import annotations

import time
from typing import Protocol

import numpy as np

from angvel.drivers.daq.base import DaqConfig, DaqConstraints, DaqDriver, DaqIdentity, RawBlock
from angvel.drivers.daq.errors import DaqConfigError, DaqStateError
from angvel.drivers.daq.sim.photodetector import DARK_V, NOISE_NAMES, DetectorNoise, Photodetector

__all__ = ["BenchDaq", "BenchSignal", "DarkDetector", "SignalClock"]


class SignalClock(Protocol):
    """The time a :class:`BenchSignal` runs on: simulated seconds, free-running or ``paced``
    to the wall clock (the virtual bench's :class:`~angvel.drivers.bench.BenchClock` is one)."""

    @property
    def paced(self) -> bool:
        """True when simulated time keeps step with the wall clock."""

    def now(self) -> float:
        """Simulated time, s."""

    def sleep(self, seconds: float) -> None:
        """Advance (or, paced, wait) ``seconds`` s."""


class BenchSignal(Protocol):
    """What the bench DAQ samples: ``clock``, ``epoch`` (host ``time.time()`` at the clock's
    zero, s) and the detector output at simulated times."""

    @property
    def clock(self) -> SignalClock:
        """The signal's clock."""

    @property
    def epoch(self) -> float:
        """Host time (Unix s) of the clock's zero."""

    def detector_volts(self, t: np.ndarray, fs_hz: float) -> np.ndarray:
        """The detector output at times ``t`` (s, increasing) sampled at ``fs_hz``, V."""


class _OwnTime:
    """A :class:`SignalClock` of its own for the dark detector: simulated time that runs free
    (``sleep`` advances it at once) or, ``paced``, is wall-clock time since it was made."""

    def __init__(self, paced: bool) -> None:
        self.paced = bool(paced)
        self._wall0 = time.monotonic()
        self._t = 0.0

    def now(self) -> float:
        """Simulated time, s."""
        return time.monotonic() - self._wall0 if self.paced else self._t

    def sleep(self, seconds: float) -> None:
        """Advance ``seconds`` s (negative: 0); paced, wait that long."""
        if self.paced:
            time.sleep(max(0.0, float(seconds)))
        else:
            self._t += max(0.0, float(seconds))


class DarkDetector:
    """The bench's photodetector with no light on it (a :class:`BenchSignal`): its dark level
    :data:`~angvel.drivers.daq.sim.photodetector.DARK_V`, drifts and noise
    (:class:`~angvel.drivers.daq.sim.photodetector.DetectorNoise` named ``noise``: default or
    none), seeded by ``seed``, on a time of its own, free-running or ``paced``. Raises
    ParameterError for an unknown noise name."""

    def __init__(self, noise: str = "default", seed: int = 0, paced: bool = False) -> None:
        # no light reaches it, so the gain never matters
        self._detector = Photodetector(DetectorNoise.named(noise), np.random.default_rng(seed), gain_v_per_w=0.0,
                                       dark_v=DARK_V)
        self.clock: SignalClock = _OwnTime(paced)
        self.epoch = time.time()

    def detector_volts(self, t: np.ndarray, fs_hz: float) -> np.ndarray:
        """The dark detector's output at times ``t`` (s), V."""
        return self._detector.volts(np.zeros(t.size), t, fs_hz)


class BenchDaq(DaqDriver):
    """The bench's DAQ (registry name ``"bench"``): samples a :class:`BenchSignal` at fs on
    its clock. Constraints like the NI USB-6215 (≤ 250 kS/s, ±10/5/1/0.2 V), one channel,
    16-bit ADC; ``block_samples`` per read.

    Made by the registry (``create_driver("bench", seed=…, imperfections=…, paced=…)``) it
    samples a :class:`DarkDetector` of its own, made when it opens: the detector's dark level,
    drifts and noise (``imperfections``: ``"default"`` or ``"none"``, the bench's names),
    seeded by ``seed``. The DAQ that sees a virtual bench's mirrors is made with
    :meth:`on_bench`. Raises DaqConfigError for a bad option.
    """

    name = "bench"

    def __init__(self, seed: int = 0, imperfections: str = "default", paced: bool = False,
                 block_samples: int = 8192) -> None:
        super().__init__()
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise DaqConfigError(f"bench DAQ: seed must be an integer >= 0, got {seed!r}")
        if imperfections not in NOISE_NAMES:
            raise DaqConfigError(f"bench DAQ: imperfections must be one of {NOISE_NAMES}, got {imperfections!r}")
        if isinstance(block_samples, bool) or not isinstance(block_samples, int) or block_samples < 1:
            raise DaqConfigError(f"bench DAQ: block_samples must be an integer >= 1, got {block_samples!r}")
        # (seed, imperfections, paced) of the dark detector to make on open; None on a given signal
        self._own: tuple[int, str, bool] | None = (seed, imperfections, bool(paced))
        self._signal: BenchSignal | None = None
        self._block = block_samples
        self._cfg: DaqConfig | None = None
        self._t0 = 0.0
        self._count = 0

    @classmethod
    def on_bench(cls, bench: BenchSignal, block_samples: int = 8192) -> BenchDaq:
        """A DAQ sampling ``bench``'s photodetector (the bench owns the signal; closing the DAQ
        leaves it). Raises DaqConfigError for a bad ``block_samples``."""
        daq = cls(block_samples=block_samples)
        daq._own = None
        daq._signal = bench
        return daq

    @property
    def signal(self) -> BenchSignal:
        """What this DAQ samples: the bench it was made on, or its own dark detector. Raises
        DaqStateError for a registry-made DAQ that is not open (its detector exists only
        while it is)."""
        if self._signal is None:
            raise DaqStateError("bench DAQ: its dark detector exists only while the DAQ is open")
        return self._signal

    def _do_open(self) -> tuple[DaqIdentity, DaqConstraints]:
        if self._own is not None:
            seed, imperfections, paced = self._own
            self._signal = DarkDetector(imperfections, seed, paced)
        ident = DaqIdentity("angvel", "BENCH-DAQ", "BENCH0001", "1.0",
                            "virtual bench" if self._own is None else "dark detector")
        return ident, DaqConstraints(100.0, 250_000.0, (10.0, 5.0, 1.0, 0.2), (0,))

    def _do_close(self) -> None:
        self._cfg = None
        if self._own is not None:
            self._signal = None

    def _do_configure(self, config: DaqConfig) -> DaqConfig:
        self._cfg = config
        return config

    def _do_start(self) -> None:
        self._t0 = self.signal.clock.now()
        self._count = 0

    @property
    def start_time(self) -> float:
        """Signal-clock time of sample 0 of the run, s."""
        return self._t0

    def _do_read(self, timeout_s: float) -> RawBlock | None:
        assert self._cfg is not None
        fs = self._cfg.rate_hz
        n = self._block
        signal = self.signal
        clock = signal.clock
        if clock.paced:
            n = max(1, min(n, int(timeout_s * fs)))
        t = self._t0 + (self._count + np.arange(n, dtype=np.float64)) / fs
        clock.sleep(max(0.0, float(t[-1]) - clock.now()))
        volts = signal.detector_volts(t, fs)
        lsb = float(np.float32(self._cfg.range_v / 32768.0))
        codes = np.clip(np.rint(volts / lsb), -32768, 32767)
        block = RawBlock(self._count, codes * lsb, signal.epoch + float(t[-1]))
        self._count += n
        return block

    def _do_stop(self) -> int | None:
        return self._count

    def _describe_port(self) -> str:
        return "virtual bench" if self._own is None else "dark detector"
