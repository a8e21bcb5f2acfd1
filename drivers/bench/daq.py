"""The bench DAQ: samples the bench's photodetector on the bench clock."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from angvel.drivers.daq.base import (
    DaqConfig,
    DaqConstraints,
    DaqDriver,
    DaqIdentity,
    RawBlock,
)
from angvel.drivers.bench.imperfections import IMPERFECTIONS
from angvel.drivers.daq.errors import DaqConfigError, DaqStateError

if TYPE_CHECKING:
    from angvel.drivers.bench.virtual import VirtualBench


class BenchDaq(DaqDriver):
    """The bench's DAQ (registry name ``"bench"``): samples the virtual bench's photodetector at
    fs on the bench clock. Constraints like the NI USB-6215 (≤ 250 kS/s, ±10/5/1/0.2 V), one
    channel, 16-bit ADC; ``block_samples`` per read.

    Made by the registry (``create_driver("bench", seed=…, imperfections=…, paced=…)``) it
    builds a virtual bench of its own when opened and closes it with itself: nothing is shown
    on that bench's SLM or DMD, so it records the detector's dark level, drifts and noise. The
    validation's virtual bench makes the DAQ that sees its mirrors with :meth:`on_bench`.
    Raises DaqConfigError for a bad option.
    """

    name = "bench"

    def __init__(self, seed: int = 0, imperfections: str = "default", paced: bool = False,
                 block_samples: int = 8192) -> None:
        super().__init__()
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise DaqConfigError(f"bench DAQ: seed must be an integer >= 0, got {seed!r}")
        if imperfections not in IMPERFECTIONS:
            raise DaqConfigError(f"bench DAQ: imperfections must be one of {IMPERFECTIONS}, got {imperfections!r}")
        if isinstance(block_samples, bool) or not isinstance(block_samples, int) or block_samples < 1:
            raise DaqConfigError(f"bench DAQ: block_samples must be an integer >= 1, got {block_samples!r}")
        # (seed, imperfections, paced) of the bench to build on open; None on a given bench
        self._own: tuple[int, str, bool] | None = (seed, imperfections, bool(paced))
        self._bench: VirtualBench | None = None
        self._block = block_samples
        self._cfg: DaqConfig | None = None
        self._t0 = 0.0
        self._count = 0

    @classmethod
    def on_bench(cls, bench: VirtualBench, block_samples: int = 8192) -> BenchDaq:
        """The DAQ of ``bench`` (which owns it and its devices)."""
        daq = cls(block_samples=block_samples)
        daq._own = None
        daq._bench = bench
        return daq

    @property
    def bench(self) -> VirtualBench:
        """The bench whose photodetector this DAQ samples. Raises DaqStateError for a
        registry-made DAQ that is not open (its bench exists only while it is)."""
        if self._bench is None:
            raise DaqStateError("bench DAQ: its virtual bench exists only while the DAQ is open")
        return self._bench

    def _do_open(self) -> tuple[DaqIdentity, DaqConstraints]:
        if self._own is not None:
            from angvel.drivers.bench.imperfections import BenchImperfections
            from angvel.drivers.bench.virtual import VirtualBench  # it imports this module

            seed, imperfections, paced = self._own
            self._bench = VirtualBench(BenchImperfections.named(imperfections), rng=np.random.default_rng(seed),
                                       paced=paced)
        ident = DaqIdentity("angvel", "BENCH-DAQ", "BENCH0001", "1.0", "virtual bench")
        return ident, DaqConstraints(100.0, 250_000.0, (10.0, 5.0, 1.0, 0.2), (0,))

    def _do_close(self) -> None:
        self._cfg = None
        if self._own is not None and self._bench is not None:
            bench, self._bench = self._bench, None
            bench.close()

    def _do_configure(self, config: DaqConfig) -> DaqConfig:
        self._cfg = config
        return config

    def _do_start(self) -> None:
        self._t0 = self.bench.clock.now()
        self._count = 0

    @property
    def start_time(self) -> float:
        """Bench time of sample 0 of the run, s."""
        return self._t0

    def _do_read(self, timeout_s: float) -> RawBlock | None:
        assert self._cfg is not None
        fs = self._cfg.rate_hz
        n = self._block
        if self.bench.clock.paced:
            n = max(1, min(n, int(timeout_s * fs)))
        t = self._t0 + (self._count + np.arange(n, dtype=np.float64)) / fs
        clock = self.bench.clock
        clock.sleep(max(0.0, float(t[-1]) - clock.now()))
        volts = self.bench.detector_volts(t, fs)
        lsb = float(np.float32(self._cfg.range_v / 32768.0))
        codes = np.clip(np.rint(volts / lsb), -32768, 32767)
        block = RawBlock(self._count, codes * lsb, self.bench.epoch + float(t[-1]))
        self._count += n
        return block

    def _do_stop(self) -> int | None:
        return self._count

    def _describe_port(self) -> str:
        return "virtual bench"
