"""Simulated transits: a trajectory sampled through the blurred field, then the detector (Eq. 1).

V(t) ∝ [g * I](x(t), y(t)) + n(t): the particle-blurred intensity is sampled at fs along
the part of the trajectory on the grid (sub-pixel, bilinear; or pixel-snapped for a DMD
video scene), then passed through the scene's detector model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from angvel.instrument.errors import ParameterError, TrajectoryError
from angvel.instrument.sim.beams import DARK_LEVEL
from angvel.instrument.sim.field import BlurredField, FieldCache
from angvel.instrument.sim.fieldbank import FieldBank
from angvel.instrument.sim.sampler import OrbitSet
from angvel.instrument.sim.scene import Scene
from angvel.instrument.sim.trajectory import GridPass, Trajectory

#: Default upper bound on the samples of one transit (400 MB of float64).
MAX_TRANSIT_SAMPLES = 50_000_000

_BATCH_ORBITS = 128


@dataclass(frozen=True, eq=False)
class Transit:
    """One simulated transit.

    power: noiseless collected power along the pass, px² × relative intensity;
    signal: detector output, V (equal to gain·power + offset for a noiseless detector);
    fs: Hz; grid_pass: where the pass starts and how long it lasts; empty: the particle
    never collects light above 1e-12 of the field's peak (``reason`` says so).
    """

    trajectory: Trajectory
    grid_pass: GridPass
    fs: float
    power: np.ndarray
    signal: np.ndarray
    empty: bool
    reason: str = ""

    @property
    def n_samples(self) -> int:
        """Number of samples, from the first to the last with the particle on the grid."""
        return int(self.power.size)

    @property
    def duration(self) -> float:
        """Time on the grid, s."""
        return self.grid_pass.duration

    @property
    def peak(self) -> float:
        """Largest noiseless collected power, px²."""
        return float(self.power.max()) if self.power.size else 0.0


class Simulator:
    """Simulates transits for one scene, building its blurred field once (cached).

    cache: a :class:`FieldCache` to share fields between simulators (a private one if None);
    max_samples: refuse transits longer than this many samples (TrajectoryError), so an
    extreme Ω or fs gives a clear error instead of exhausting memory.
    """

    def __init__(
        self, scene: Scene, cache: FieldCache | None = None, max_samples: int = MAX_TRANSIT_SAMPLES
    ) -> None:
        self.scene = scene
        self.cache = cache if cache is not None else FieldCache()
        self.max_samples = int(max_samples)
        self._bank: FieldBank | None = None

    @property
    def bank(self) -> FieldBank:
        """The scene's :class:`~angvel.instrument.sim.fieldbank.FieldBank` (fields for drawn
        particle radii and beam imperfections), created on first use and kept with the simulator."""
        if self._bank is None:
            s = self.scene
            self._bank = FieldBank(s.beam, s.particle.kernel, s.grid, s.particle.radius)
        return self._bank

    @property
    def field(self) -> BlurredField:
        """The scene's blurred field (built on first use)."""
        s = self.scene
        return self.cache.get(s.beam, s.particle, s.grid)

    def sample_count(self, gp: GridPass) -> int:
        """Samples of a pass: the entry sample and every 1/fs after it while on the grid."""
        n = math.floor(gp.duration * self.scene.fs * (1 + 1e-12)) + 1
        if n > self.max_samples:
            raise TrajectoryError(
                f"transit would need {n} samples (duration {gp.duration:.6g} s at fs = "
                f"{self.scene.fs:g} Hz), more than max_samples = {self.max_samples}"
            )
        return n

    def clean_power(self, trajectory: Trajectory) -> tuple[GridPass, np.ndarray]:
        """The pass and its noiseless collected power (px²). Raises TrajectoryError if the
        trajectory never reaches the grid."""
        gp = trajectory.grid_pass(self.scene.grid)
        if gp is None:
            raise TrajectoryError(f"trajectory {trajectory.describe()} never crosses the grid")
        n = self.sample_count(gp)
        t = np.arange(n, dtype=np.float64) / self.scene.fs
        if not gp.full_orbit:
            t[-1] = min(t[-1], gp.duration)
        x, y = trajectory.positions(gp, t)
        return gp, self.field.sample(x, y, snap=self.scene.pixel_snap, check=False)

    def transit(
        self, trajectory: Trajectory, rng: np.random.Generator | None = None, noise: bool = True
    ) -> Transit:
        """Simulate one transit of ``trajectory``.

        rng: needed when ``noise`` is True and the scene's detector is noisy.
        noise=False returns the detector's deterministic response (gain, offset, filter, ADC).
        Raises TrajectoryError (never on the grid, too many samples) or ParameterError.
        """
        gp, power = self.clean_power(trajectory)
        det = self.scene.detector
        if not noise:
            from dataclasses import replace

            det = replace(det, noise_std=0.0, shot_counts_per_unit=None)
        elif not det.is_noiseless and rng is None:
            raise ParameterError("a noisy scene needs an explicit numpy.random.Generator (rng)")
        sig = det.apply(power, self.scene.fs, rng)
        peak = float(power.max())
        empty = peak <= DARK_LEVEL * self.field.peak
        reason = ""
        if empty:
            reason = (
                f"empty transit: the orbit crosses the grid but never reaches the lit beam "
                f"(peak collected power {peak:.3g} px² vs field peak {self.field.peak:.4g} px²)"
            )
        return Transit(trajectory, gp, self.scene.fs, power, sig, empty, reason)

    def clean_power_batch(self, orbits: OrbitSet) -> list[np.ndarray]:
        """Noiseless power (px²) of many arc transits in one vectorized pass — the fast path
        for training sets and benchmarks. Orbits that never reach the grid give an empty array.
        """
        out: list[np.ndarray] = []
        # Chunks keep the working set in cache: one huge gather is memory-bound and slower.
        for a in range(0, len(orbits), _BATCH_ORBITS):
            out += self._power_chunk(orbits.subset(slice(a, a + _BATCH_ORBITS)))
        return out

    def _power_chunk(self, orbits: OrbitSet) -> list[np.ndarray]:
        fs = self.scene.fs
        grid = self.scene.grid
        trajectories = orbits.trajectories()
        passes = [tr.grid_pass(grid) for tr in trajectories]
        counts = np.array(
            [0 if gp is None else self.sample_count(gp) for gp in passes], dtype=np.int64
        )
        total = int(counts.sum())
        if total == 0:
            return [np.empty(0) for _ in trajectories]
        theta0 = np.array([0.0 if gp is None else gp.start for gp in passes])
        starts = np.cumsum(counts) - counts
        t = (np.arange(total, dtype=np.float64) - np.repeat(starts, counts)) / fs
        theta = np.repeat(theta0, counts) + np.repeat(orbits.omega, counts) * t
        R = np.repeat(orbits.R, counts)
        xs = np.repeat(orbits.D * np.cos(orbits.phi), counts) + R * np.cos(theta)
        ys = np.repeat(orbits.D * np.sin(orbits.phi), counts) + R * np.sin(theta)
        values = self.field.sample(xs, ys, snap=self.scene.pixel_snap, check=False)
        return np.split(values, np.cumsum(counts)[:-1])
