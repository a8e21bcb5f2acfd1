"""A continuous detector signal with particles arriving as a flow, plus its ground truth.

Particles arrive one at a time (never two in the beam at once): after each transit the
stream waits a gap of ``min_gap + Exp(1/rate_hz)`` — the dead-time-shifted Poisson process
of Sec. 2, where ``min_gap`` is ``flow.min_gap_fraction`` × the scene's mean transit time.
Orbits come from the training-range sampler, or, for a scene whose ``[flow]`` is a flow about
one axis (:mod:`angvel.instrument.sim.flow`: solid-body, free vortex, Rankine), from that flow:
every orbit centred on its axis, R drawn over the band that reaches the petals, Ω = Ω(R) times
the turbulent factor (:meth:`FlowStream.probe_omega` is the flow's Ω at the probe). The stream is produced in blocks of any size
(:meth:`FlowStream.read`); the result does not depend on the block sizes, because orbits,
gaps and noise are drawn from three independent child generators.

A scene with a ``[nuisance]`` table (:mod:`angvel.instrument.sim.nuisance`) also draws, from
two more child generators, the run's conditions (noise σ, gain, offset, beam imperfections,
pixel snapping) once and each transit's particle radius; with ``per_transit_runs=True`` (training
sets) every transit draws the run's conditions anew, so that a set covers the whole envelope.
Slow gain and offset drifts follow an Ornstein–Uhlenbeck process sample by sample. The values
each transit was simulated with are in its truth row. A scene without nuisances draws nothing
more: its streams are bit-for-bit those of earlier versions.
"""

from __future__ import annotations

import csv
import math
from collections import deque
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from angvel.instrument.errors import ParameterError
from angvel.instrument.sim.fieldbank import FieldBank
from angvel.instrument.sim.flow import FlowField, Fluctuation
from angvel.instrument.sim.nuisance import ConditionDrawer, Conditions, Drift, NominalValues
from angvel.instrument.sim.sampler import probe_reach, sample_orbits
from angvel.instrument.sim.scene import Scene
from angvel.instrument.sim.simulator import Simulator
from angvel.instrument.sim.trajectory import ArcTrajectory, GridPass, Trajectory

#: Orbits simulated (noise-free) to estimate a scene's mean transit time.
PILOT_ORBITS = 256
#: An endless flow (``n_transits`` None, a simulated DAQ's) keeps the truth of about its last
#: this-many transits (between half and all of it), so a long run's memory stays bounded; a
#: finite flow keeps every transit's.
ENDLESS_TRUTH_KEPT = 4096

TRUTH_COLUMNS = (
    "index", "start", "stop", "omega", "R", "D", "phi", "direction", "peak", "full_orbit",
    "particle_radius", "noise_std", "gain", "offset", "waist", "imbalance", "phase_error",
    "ellipticity", "ellipticity_angle", "pedestal", "pixel_snap",
)
#: The truth columns that record a transit's simulated conditions (empty in older tables).
CONDITION_COLUMNS = TRUTH_COLUMNS[10:]


@dataclass(frozen=True)
class TransitTruth:
    """Ground truth of one transit in a stream.

    start, stop: sample indices [start, stop) while the particle is on the grid; omega: rad/s
    (signed); R, D: px; phi: rad; direction: "ccw" | "cw"; peak: largest noiseless collected
    power, px²; full_orbit: the orbit never leaves the grid (one revolution simulated).
    The conditions it was simulated with (:class:`~angvel.instrument.sim.nuisance.Conditions`):
    particle_radius (px), noise_std (V), gain, offset (V), waist, imbalance, phase_error (rad),
    ellipticity, ellipticity_angle (rad), pedestal, pixel_snap; None when a truth table read
    from an older file does not have them.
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
    particle_radius: float | None = None
    noise_std: float | None = None
    gain: float | None = None
    offset: float | None = None
    waist: float | None = None
    imbalance: float | None = None
    phase_error: float | None = None
    ellipticity: float | None = None
    ellipticity_angle: float | None = None
    pedestal: float | None = None
    pixel_snap: bool | None = None


class _OrnsteinUhlenbeck:
    """A stationary OU process sampled at fs, drawn block by block from its own generator
    (the same sequence whatever the block sizes): x[k+1] = ρ·x[k] + √(1 − ρ²)·rms·ξ[k],
    ρ = exp(−1/(fs·τ))."""

    def __init__(self, drift: Drift, fs: float, rng: np.random.Generator) -> None:
        self.rho = math.exp(-1.0 / (fs * drift.time_s))
        self.scale = math.sqrt(1.0 - self.rho * self.rho) * drift.rms
        self.rng = rng
        self.x = drift.rms * float(rng.standard_normal())

    def read(self, n: int) -> np.ndarray:
        from scipy.signal import lfilter

        xi = self.scale * self.rng.standard_normal(n)
        out, zf = lfilter([1.0], [1.0, -self.rho], xi, zi=[self.rho * self.x])
        if n:
            self.x = float(out[-1])
        return out


def mean_transit_time(scene: Scene, rng: np.random.Generator) -> float:
    """Mean time on the grid (s) of :data:`PILOT_ORBITS` orbits drawn over the training ranges
    (geometry only: no signal is simulated)."""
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
    scene's ``flow.rate_hz``; simulator: share a field cache; per_transit_runs: draw the run's
    nuisance conditions anew for every transit (training sets; see the module docstring);
    training_draws: draw orbits as a training set does — over the scene's training ranges, or,
    for a scene with ``training.orbits = "flow"``, from its flow kind with the axis and Ω drawn
    per transit over those ranges; False (a measurement): the flow's own fixed values, or the
    training ranges for a scene of independent orbits;
    flank_cut: a fraction f in (0, 1) — every sample of a transit's collected power below f × its
    peak is set to zero before the detector, so the faint flanks hold noise only (the flank test:
    estimates must not depend on them); None keeps the flanks.
    Attributes: ``truth`` (one :class:`TransitTruth` per scheduled transit; an endless flow
    keeps only its latest, :data:`ENDLESS_TRUTH_KEPT`, and counts the others in
    ``truth_dropped``), ``run`` (the
    run's drawn conditions, a dict; the scene's own values without nuisances).
    """

    def __init__(
        self,
        scene: Scene,
        rng: np.random.Generator,
        n_transits: int | None = None,
        rate_hz: float | None = None,
        simulator: Simulator | None = None,
        per_transit_runs: bool = False,
        flank_cut: float | None = None,
        training_draws: bool = False,
    ) -> None:
        if not isinstance(rng, np.random.Generator):
            raise ParameterError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        if n_transits is not None and n_transits < 0:
            raise ParameterError(f"n_transits must be >= 0, got {n_transits}")
        if flank_cut is not None and not (isinstance(flank_cut, (int, float)) and 0.0 < flank_cut < 1.0):
            raise ParameterError(f"flank_cut must be a fraction of the peak in (0, 1), got {flank_cut!r}")
        self.flank_cut = None if flank_cut is None else float(flank_cut)
        rate = scene.flow.rate_hz if rate_hz is None else rate_hz
        if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
            raise ParameterError(f"rate_hz must be a finite rate > 0 per s, got {rate!r}")
        self.scene = scene
        self.sim = simulator or Simulator(scene)
        self.n_transits = n_transits
        self.rate_hz = float(rate)
        pilot_rng, self._orbit_rng, self._gap_rng, self._noise_rng = rng.spawn(4)
        self.mean_transit_s = mean_transit_time(scene, pilot_rng)
        self.min_gap_s = scene.flow.min_gap_fraction * self.mean_transit_s
        self.truth: list[TransitTruth] = []
        self.truth_dropped = 0  # oldest transits of an endless flow no longer in `truth`
        self.redrawn = 0  # orbits that never reached the grid and were drawn again
        self._pending: deque[tuple[int, np.ndarray]] = deque()
        self._sigma_now = scene.detector.noise_std
        self._position = 0
        self._next_start = self._gap_samples()
        self._end: int | None = None if n_transits != 0 else self._next_start
        self._det = scene.detector
        self._velocity = scene.flow.velocity
        self._flow_training = bool(training_draws) and scene.training.orbits == "flow"
        if training_draws and not self._flow_training:
            self._velocity = FlowField()  # a training set of independent orbits
        self._fluctuation: Fluctuation | None = None
        if not self._velocity.is_orbits:
            # its own child of the orbit generator (spawning does not advance it): a flow of
            # independent orbits draws exactly what it drew before flows existed
            self._fluctuation = Fluctuation(self._velocity, self._orbit_rng.spawn(1)[0])
            self._reach = probe_reach(scene)
        self._setup_conditions(rng, per_transit_runs)
        self._det_state = self._det.new_state(scene.fs)

    def _setup_conditions(self, rng: np.random.Generator, per_transit_runs: bool) -> None:
        scene, det = self.scene, self.scene.detector
        self._drawer = ConditionDrawer(scene.nuisance, NominalValues.of_scene(scene))
        self._nuisance = not scene.nuisance.is_empty
        self._per_transit = bool(per_transit_runs) and self._nuisance
        self.run: dict = {
            "noise_std": det.noise_std, "gain": det.gain, "offset": det.offset, "waist": 1.0,
            "imbalance": 1.0, "phase_error": 0.0, "ellipticity": 1.0, "ellipticity_angle": 0.0,
            "pedestal": 0.0, "pixel_snap": scene.pixel_snap,
        }
        self._bank: FieldBank | None = None
        self._gain_drift = self._offset_drift = None
        self._sigma_steps: deque[tuple[int, float]] = deque()
        if not self._nuisance:
            return  # no extra draws: the stream is bit-for-bit that of a scene without nuisances
        run_rng, self._transit_rng, drift_rng = rng.spawn(3)
        self.run = self._drawer.draw_run(run_rng)
        n = scene.nuisance
        if n.varies_beam or n.pixel_snap is not None:
            self._bank = self.sim.bank
        g_rng, o_rng = drift_rng.spawn(2)
        if n.gain_drift is not None:
            self._gain_drift = _OrnsteinUhlenbeck(n.gain_drift, scene.fs, g_rng)
        if n.offset_drift is not None:
            self._offset_drift = _OrnsteinUhlenbeck(n.offset_drift, scene.fs, o_rng)
        self._upcoming = self._draw_conditions()
        if self._per_transit:
            self._sigma_now = self._upcoming.noise_std
            # gain and noise enter per transit (power scaled, noise added in read); the offset
            # stays the run's: one DC level per stream, as a DAQ would see it
            self._det = replace(det, offset=self.run["offset"], noise_std=0.0)
        else:
            self._det = replace(det, gain=self.run["gain"], offset=self.run["offset"],
                                noise_std=self.run["noise_std"])

    def _draw_conditions(self) -> Conditions:
        """The next transit's conditions (drawn one transit ahead, so that its noise level can
        switch at the end of the transit before it, whatever the block sizes)."""
        run = self.run
        if self._per_transit:
            run = {**self._drawer.draw_run(self._transit_rng), "offset": self.run["offset"]}
        return self._drawer.draw_transit(self._transit_rng, run)

    def _transit_power(self, orbit: Trajectory) -> tuple[GridPass, np.ndarray, Conditions]:
        """The pass, noiseless power (px², with a per-transit gain folded in) and conditions."""
        if not self._nuisance:
            gp, power = self.sim.clean_power(orbit)
            return gp, power, Conditions(particle_radius=self.scene.particle.radius, **self.run)
        c = self._upcoming
        self._upcoming = self._draw_conditions()
        if self._bank is None:
            gp, power = self.sim.clean_power(orbit)
        else:
            found = orbit.grid_pass(self.scene.grid)
            if found is None:
                raise ParameterError(f"trajectory {orbit.describe()} never crosses the grid")
            gp = found
            n = self.sim.sample_count(gp)
            t = np.arange(n, dtype=np.float64) / self.scene.fs
            if not gp.full_orbit:
                t[-1] = min(t[-1], gp.duration)
            x, y = orbit.positions(gp, t)
            power = self._bank.sample(x, y, c)
        if self._per_transit:
            power = power * (c.gain / self._det.gain)
        return gp, power, c

    @property
    def probe_omega(self) -> float | None:
        """The flow's true Ω at the probe, rad/s (signed like the orbits), for a flow about one
        axis; None for independent orbits."""
        v = self._velocity
        if v.is_orbits:
            return None
        return v.probe_omega if v.direction == "ccw" else -v.probe_omega

    def _draw_orbit(self, start: int) -> ArcTrajectory:
        """The next transit's orbit (its particle arrives at sample ``start``)."""
        v = self._velocity
        if v.is_orbits:
            return sample_orbits(self.scene, 1, self._orbit_rng).trajectory(0)
        assert self._fluctuation is not None
        if self._flow_training:
            v = self._training_flow()
        R = float(v.draw_radii(self._reach, 1, self._orbit_rng)[0])
        omega = float(v.omega_at(R)) * self._fluctuation.factor(start / self.scene.fs)
        return ArcTrajectory(R=R, D=v.axis_D, phi=v.axis_phi, omega=omega if v.direction == "ccw" else -omega)

    def _training_flow(self) -> FlowField:
        """One transit's flow of a ``training.orbits = "flow"`` scene: the axis at D uniform in
        area over training.D and φ uniform over training.phi, the flow's Ω parameter uniform
        over training.omega, the direction as training.direction says."""
        t, rng = self.scene.training, self._orbit_rng
        D = math.sqrt(rng.uniform(t.D[0] ** 2, t.D[1] ** 2))
        phi = float(rng.uniform(*t.phi))
        omega = float(rng.uniform(*t.omega))
        direction = t.direction if t.direction != "both" else ("ccw" if rng.uniform() < 0.5 else "cw")
        return replace(self._velocity, omega=omega, axis_D=D, axis_phi=phi, direction=direction)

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
                orbit = self._draw_orbit(self._next_start)
                if orbit.grid_pass(self.scene.grid) is not None:
                    break
                self.redrawn += 1
            gp, power, c = self._transit_power(orbit)
            peak = float(power.max())
            if self.flank_cut is not None:
                # no rng is drawn here, so the cut stream has the same transits and noise
                power = np.where(power >= self.flank_cut * peak, power, 0.0)
            start = self._next_start
            if self._per_transit:
                # the next transit's noise level starts where this one ends
                self._sigma_steps.append((start + power.size, self._upcoming.noise_std))
            self.truth.append(
                TransitTruth(
                    index=self.truth_dropped + len(self.truth),
                    start=start,
                    stop=start + power.size,
                    omega=orbit.omega,
                    R=orbit.R,
                    D=orbit.D,
                    phi=orbit.phi,
                    direction="ccw" if orbit.omega > 0 else "cw",
                    peak=peak,
                    full_orbit=gp.full_orbit,
                    particle_radius=c.particle_radius,
                    noise_std=c.noise_std,
                    gain=c.gain,
                    offset=c.offset,
                    waist=c.waist,
                    imbalance=c.imbalance,
                    phase_error=c.phase_error,
                    ellipticity=c.ellipticity,
                    ellipticity_angle=c.ellipticity_angle,
                    pedestal=c.pedestal,
                    pixel_snap=c.pixel_snap,
                )
            )
            self._pending.append((start, power))
            self._next_start = start + power.size + self._gap_samples()
            if self.n_transits is None and len(self.truth) > ENDLESS_TRUTH_KEPT:
                drop = len(self.truth) - ENDLESS_TRUTH_KEPT // 2
                del self.truth[:drop]
                self.truth_dropped += drop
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
        if self._nuisance:
            power = self._perturb(power, a, b)
        return self._det.apply(power, self.scene.fs, self._noise_rng, self._det_state)

    def _perturb(self, power: np.ndarray, a: int, b: int) -> np.ndarray:
        """Drifts and per-transit noise on samples [a, b) (power units: V / detector gain)."""
        g = self._det.gain
        if self._gain_drift is not None:
            power = power * (1.0 + self._gain_drift.read(b - a))
        if self._offset_drift is not None:
            power = power + self._offset_drift.read(b - a) / g
        if self._per_transit:
            sigma = np.full(b - a, self._sigma_now)
            while self._sigma_steps and self._sigma_steps[0][0] < b:
                at, s = self._sigma_steps.popleft()
                sigma[max(at, a) - a:] = s
                self._sigma_now = s
            power = power + (sigma / g) * self._noise_rng.standard_normal(b - a)
        return power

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
            for key in CONDITION_COLUMNS:
                v = d[key]
                d[key] = "" if v is None else (str(v) if isinstance(v, bool) else repr(float(v)))
            w.writerow(d)


def read_truth_csv(path: str | Path) -> list[TransitTruth]:
    """Read a truth table written by :func:`write_truth_csv` (older tables without the
    condition columns read with those fields None)."""
    out = []

    def cond(row: dict, key: str) -> float | bool | None:
        v = row.get(key) or ""
        if v == "":
            return None
        return v == "True" if key == "pixel_snap" else float(v)

    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            extra = {key: cond(row, key) for key in CONDITION_COLUMNS}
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
                    **extra,  # type: ignore[arg-type]
                )
            )
    return out
