"""A continuous detector signal with particles arriving as a flow, plus its ground truth.

Particles arrive one at a time (never two in the beam at once): after each transit the
stream waits a gap of ``min_gap + Exp(1/rate_hz)`` — the dead-time-shifted Poisson process
of Sec. 2, where ``min_gap`` is ``flow.min_gap_fraction`` × the scene's mean transit time.
Orbits come from the training-range sampler. The stream is produced in blocks of any size
(:meth:`FlowStream.read`); the result does not depend on the block sizes, because orbits,
gaps and noise are drawn from three independent child generators.
"""

from __future__ import annotations

import csv
import math
from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from angvel.instrument.errors import ParameterError
from angvel.instrument.sim.sampler import sample_orbits
from angvel.instrument.sim.scene import Scene
from angvel.instrument.sim.simulator import Simulator

#: Orbits simulated (noise-free) to estimate a scene's mean transit time.
PILOT_ORBITS = 256

TRUTH_COLUMNS = (
    "index", "start", "stop", "omega", "R", "D", "phi", "direction", "peak", "full_orbit",
)


@dataclass(frozen=True)
class TransitTruth:
    """Ground truth of one transit in a stream.

    start, stop: sample indices [start, stop) while the particle is on the grid; omega: rad/s
    (signed); R, D: px; phi: rad; direction: "ccw" | "cw"; peak: largest noiseless collected
    power, px²; full_orbit: the orbit never leaves the grid (one revolution simulated).
    """

    index: int
    start: int
    stop: int
    omega: float
    R: float
    D: float
    phi: float
    direction: str
    peak: float
    full_orbit: bool


def mean_transit_time(scene: Scene, rng: np.random.Generator, simulator: Simulator | None = None) -> float:
    """Mean time on the grid (s) of :data:`PILOT_ORBITS` orbits drawn over the training ranges."""
    sim = simulator or Simulator(scene)
    orbits = sample_orbits(scene, PILOT_ORBITS, rng)
    durations = []
    for tr in orbits.trajectories():
        gp = tr.grid_pass(scene.grid)
        if gp is not None:
            durations.append(gp.duration)
    if not durations:
        raise ParameterError(f"no orbit of scene {scene.name!r} reaches its grid")
    return float(np.mean(durations))


class FlowStream:
    """Block-wise generator of a flow's detector signal (V) and its transit truth.

    scene: what to simulate; rng: the seeded generator everything is drawn from;
    n_transits: stop scheduling after this many (None: endless); rate_hz: overrides the
    scene's ``flow.rate_hz``; simulator: share a field cache.
    """

    def __init__(
        self,
        scene: Scene,
        rng: np.random.Generator,
        n_transits: int | None = None,
        rate_hz: float | None = None,
        simulator: Simulator | None = None,
    ) -> None:
        if not isinstance(rng, np.random.Generator):
            raise ParameterError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        if n_transits is not None and n_transits < 0:
            raise ParameterError(f"n_transits must be >= 0, got {n_transits}")
        rate = scene.flow.rate_hz if rate_hz is None else rate_hz
        if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
            raise ParameterError(f"rate_hz must be a finite rate > 0 per s, got {rate!r}")
        self.scene = scene
        self.sim = simulator or Simulator(scene)
        self.n_transits = n_transits
        self.rate_hz = float(rate)
        pilot_rng, self._orbit_rng, self._gap_rng, self._noise_rng = rng.spawn(4)
        self.mean_transit_s = mean_transit_time(scene, pilot_rng, self.sim)
        self.min_gap_s = scene.flow.min_gap_fraction * self.mean_transit_s
        self.truth: list[TransitTruth] = []
        self.redrawn = 0  # orbits that never reached the grid and were drawn again
        self._pending: deque[tuple[int, np.ndarray]] = deque()
        self._position = 0
        self._next_start = self._gap_samples()
        self._end: int | None = None if n_transits != 0 else self._next_start
        self._det_state = scene.detector.new_state(scene.fs)

    @property
    def position(self) -> int:
        """Index of the next sample :meth:`read` returns."""
        return self._position

    @property
    def end(self) -> int | None:
        """Total length in samples once the last transit and its trailing gap are scheduled."""
        return self._end

    @property
    def finished(self) -> bool:
        """True once every requested transit and the gap after it have been read."""
        return self._end is not None and self._position >= self._end

    def _gap_samples(self) -> int:
        gap = self.min_gap_s + self._gap_rng.exponential(1.0 / self.rate_hz)
        return int(round(gap * self.scene.fs))

    def _schedule_until(self, stop: int) -> None:
        while self._end is None and self._next_start < stop:
            while True:
                orbit = sample_orbits(self.scene, 1, self._orbit_rng).trajectory(0)
                if orbit.grid_pass(self.scene.grid) is not None:
                    break
                self.redrawn += 1
            gp, power = self.sim.clean_power(orbit)
            start = self._next_start
            self.truth.append(
                TransitTruth(
                    index=len(self.truth),
                    start=start,
                    stop=start + power.size,
                    omega=orbit.omega,
                    R=orbit.R,
                    D=orbit.D,
                    phi=orbit.phi,
                    direction="ccw" if orbit.omega > 0 else "cw",
                    peak=float(power.max()),
                    full_orbit=gp.full_orbit,
                )
            )
            self._pending.append((start, power))
            self._next_start = start + power.size + self._gap_samples()
            if self.n_transits is not None and len(self.truth) >= self.n_transits:
                self._end = self._next_start

    def read(self, n: int) -> np.ndarray:
        """The next ``n`` samples of the detector signal (float64, V)."""
        if n < 0:
            raise ParameterError(f"block size must be >= 0, got {n}")
        a, b = self._position, self._position + n
        self._schedule_until(b)
        power = np.zeros(n)
        for start, p in self._pending:
            lo, hi = max(start, a), min(start + p.size, b)
            if lo < hi:
                power[lo - a : hi - a] += p[lo - start : hi - start]
        while self._pending and self._pending[0][0] + self._pending[0][1].size <= b:
            self._pending.popleft()
        self._position = b
        return self.scene.detector.apply(power, self.scene.fs, self._noise_rng, self._det_state)

    def read_to_end(self, block: int = 1 << 16) -> np.ndarray:
        """Everything up to :attr:`end` (only for a stream with ``n_transits`` set)."""
        if self.n_transits is None:
            raise ParameterError("read_to_end needs a stream with a finite n_transits")
        parts = []
        while True:
            self._schedule_until(self._position + block)
            if self._end is not None and self._position >= self._end:
                break
            limit = self._end if self._end is not None else self._position + block
            parts.append(self.read(min(block, limit - self._position)))
        return np.concatenate(parts) if parts else np.empty(0)


def write_truth_csv(truth: list[TransitTruth], path: str | Path) -> None:
    """Write a truth table as CSV with the columns of :data:`TRUTH_COLUMNS` (see docs/formats.md)."""
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=TRUTH_COLUMNS)
        w.writeheader()
        for row in truth:
            d = asdict(row)
            for key in ("omega", "R", "D", "phi", "peak"):
                d[key] = repr(float(d[key]))
            w.writerow(d)


def read_truth_csv(path: str | Path) -> list[TransitTruth]:
    """Read a truth table written by :func:`write_truth_csv`."""
    out = []
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            out.append(
                TransitTruth(
                    index=int(row["index"]),
                    start=int(row["start"]),
                    stop=int(row["stop"]),
                    omega=float(row["omega"]),
                    R=float(row["R"]),
                    D=float(row["D"]),
                    phi=float(row["phi"]),
                    direction=row["direction"],
                    peak=float(row["peak"]),
                    full_orbit=row["full_orbit"] == "True",
                )
            )
    return out
