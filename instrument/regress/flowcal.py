"""A stated flow's response by simulation: what the instrument reads for the flow it is told of.

The particles of a flow about one axis all cross the probe at one geometry — the axis at
(D, φ) from the beam, R spread over the band that reaches the petals, Ω(R) as the flow kind
says (:mod:`angvel.instrument.sim.flow`). Their mean estimate carries the model's bias at that
geometry and for that spread, which the card's held-out set (orbits over the whole prior)
averages away, and the share of estimates the model is unsure of is that geometry's, not the
prior's. When the experiment states its flow (the scene's ``[flow]``: kind, axis, an expected
Ω), the instrument can simulate it instead of reading a card: transits of exactly that flow
(:class:`~angvel.instrument.regress.dataset.DatasetSpec` with ``measured_flow``) through the
run's detector tuning, fitter preset and model, as the live run analyses its own bursts.

**What is averaged.** The particles of a free vortex do not share one Ω (Ω = α/R²: across the
probe's band it spans ~4×), but they share α, and the model estimates each particle's orbit
radius R̂ beside its Ω̂. So every estimate is first carried to the probe's distance by the
stated flow's own law, q = Ω̂ · Ω(D)/Ω(R̂) (:func:`carried_to_probe`): Ω̂ for a solid body,
Ω̂ (R̂/D)² for a free vortex, and for a Rankine vortex Ω̂ inside its core and Ω̂ (R̂/R_core)²
outside (when the core holds the probe). On the paper probe's free vortex at 400 rad/s, 1000
simulated transits through the ``default`` model: Ω̂ scatters by 43 %, q by 20 % (R̂'s own
error, ~14 %, is anti-correlated with Ω̂'s), which halves the statistical part of the flow's
interval. The run's mean of q and the points' means of q are what the calibration compares.

One simulated point (:class:`FlowPoint`) at a flow whose Ω at the probe is Ω gives m(Ω), the
mean of the unflagged estimates' q (the per-estimate flags only: the run check is what the point
sets up), its standard error, and the fraction of estimates less certain than the model's trust
limit. :func:`calibrate` inverts the run's mean estimate Ω̄: the flow's Ω is the one whose
simulated mean estimate is the run's, m(Ω) = Ω̄. The response is not proportional to Ω: the
estimates the model flags as uncertain are selected out, and which ones depends on Ω (for the
default model on the paper probe's free vortex, m rises about three times as fast as Ω just
below 400 rad/s and 1.4 times just above). So the answer is read on a weighted straight line
through three points :data:`STEP` apart around it, and the points' scatter about that line,
when larger than their errors allow, widens its uncertainty (the Birge ratio); when the line
puts the answer outside the three, they are centred on it again (at most :data:`MAX_STEPS`
points). Every point simulates the same seed at another Ω, and each new Ω is rounded to
:data:`OMEGA_DIGITS` significant digits so that a repeated measurement of a flow reuses the
cached points (:class:`FlowSimulation`).

The calibration's relative uncertainty u_sim is the inverse prediction's standard error on
that line (the points' standard errors, and their scatter about it); dΩ/dΩ̄ is the line's
inverse slope, which carries the run's Student-t half-width. The model's spread of bias
between the scenes of its envelope (:class:`~angvel.instrument.regress.aggregate.ResponseCalibration`
``scene_spread``) is added by the aggregate: the experiment lies somewhere in the model's
envelope, not necessarily at the declared scene. The simulation knows only what the scene file
says: a beam, particle or noise it misdescribes is the run check's to catch
(:mod:`angvel.instrument.regress.runcheck`), which takes this flow's fraction of uncertain
estimates as what to expect. The first point is simulated before a run starts
(:class:`~angvel.instrument.acquire.session.LiveSession`), the others after it.
"""

from __future__ import annotations

import hashlib
import json
import math
import tempfile
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from angvel.instrument import __version__
from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.errors import ModelError
from angvel.instrument.regress.runcheck import FlowShape
from angvel.instrument.sim.flow import FlowField
from angvel.instrument.sim.scene import Scene, scene_toml

#: Transits simulated per point (the ratio's standard error is about the per-burst spread over √n).
DEFAULT_TRANSITS = 1000
#: The seed of every point: the same stated flow always gives the same response.
FLOW_SEED = 20_261_217
#: Points of one calibration at most (the first included).
MAX_STEPS = 8
#: Significant digits of the Ω of a new point (so that repeated measurements reuse points).
OMEGA_DIGITS = 4
#: Relative spacing of the three points a line is drawn through.
STEP = 0.05


@dataclass(frozen=True)
class FlowCalibrationSettings:
    """How a run simulates its stated flow: n_transits per point (≥ 1), cache_dir for the
    points (None: none kept), workers (processes; None: all cores), max_steps points at most
    (≥ 3). Raises ParameterError for a bad value."""

    n_transits: int = DEFAULT_TRANSITS
    cache_dir: Path | None = None
    workers: int | None = None
    max_steps: int = MAX_STEPS

    @classmethod
    def for_user(cls, n_transits: int = DEFAULT_TRANSITS) -> "FlowCalibrationSettings":
        """The settings of ``angvel measure``, the daemon and the GUI: points kept in the
        user's cache directory (:func:`default_cache_dir`)."""
        return cls(n_transits=n_transits, cache_dir=default_cache_dir())

    def __post_init__(self) -> None:
        for name, low in (("n_transits", 1), ("max_steps", 3)):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= low):
                raise ParameterError(f"flow calibration {name} must be an integer >= {low}, got {v!r}")


def default_cache_dir() -> Path:
    """Where ``angvel measure`` keeps simulated flow points (the user's cache directory)."""
    import platformdirs

    return platformdirs.user_cache_path("angvel") / "flow-response"


def round_significant(x: float, digits: int = OMEGA_DIGITS) -> float:
    """``x`` rounded to ``digits`` significant digits (x > 0)."""
    if not (math.isfinite(x) and x > 0):
        raise ParameterError(f"an angular velocity to simulate must be finite and > 0 rad/s, got {x!r}")
    return float(round(x, digits - 1 - int(math.floor(math.log10(x)))))


def carried_to_probe(flow: FlowField, omega: np.ndarray | float, R: np.ndarray | float) -> np.ndarray:
    """Estimates carried from their particles' orbit radii to the probe's distance by the flow's
    law (module docstring): q = Ω̂ · Ω(D)/Ω(R̂), rad/s, for estimates Ω̂ (rad/s) with orbit radii
    R̂ (px) about the flow's axis at D = ``flow.axis_D``. An R̂ that is not finite and > 0 gives
    no q: NaN there, which the flow's aggregate refuses and counts (``skipped``). Raises
    SceneError for a flow of kind ``orbits`` (no law to carry by)."""
    om = np.asarray(omega, dtype=np.float64)
    r = np.asarray(R, dtype=np.float64)
    usable = np.isfinite(r) & (r > 0)
    safe = np.where(usable, r, flow.axis_D)
    factor = flow.omega_at(flow.axis_D) / flow.omega_at(safe)
    return np.where(usable, om * factor, np.nan)


@dataclass(frozen=True)
class FlowPoint:
    """One simulated point of a stated flow. rad/s unless said.

    omega: the flow's Ω at the probe simulated (its ``omega``); n_transits: transits
    simulated; n_estimates: bursts estimated; n: unflagged estimates; mean, std: of the
    unflagged estimates carried to the probe (:func:`carried_to_probe`; 0 when n is 0); uncertain: estimates less certain than the model's
    trust limit on σ_Ω/Ω (their count); mean_all, std_all: of every estimate, flagged ones
    too, carried the same way (a run's flow Ω with ``--include-flagged``; :meth:`over_all`); seconds: how long the
    point took (0 from the cache); shape_names, shape_mean, shape_var, shape_n: the mean and
    variance of the schema's own-scale shape inputs over the ``shape_n`` simulated bursts
    (:attr:`shape`; empty for a schema without them).
    """

    omega: float
    n_transits: int
    n_estimates: int
    n: int
    mean: float
    std: float
    uncertain: int
    mean_all: float = 0.0
    std_all: float = 0.0
    seconds: float = 0.0
    shape_names: tuple[str, ...] = ()
    shape_mean: tuple[float, ...] = ()
    shape_var: tuple[float, ...] = ()
    shape_n: int = 0

    def __post_init__(self) -> None:
        # a point read back from its JSON cache holds lists
        for name in ("shape_names", "shape_mean", "shape_var"):
            object.__setattr__(self, name, tuple(getattr(self, name)))

    @property
    def shape(self) -> FlowShape | None:
        """The simulated bursts' shape statistics for the run check, or None without them."""
        if not self.shape_names or self.shape_n < 2:
            return None
        return FlowShape(self.shape_names, self.shape_mean, self.shape_var, self.shape_n)

    def over_all(self) -> "FlowPoint":
        """This point with every estimate as its statistic (n, mean, std over all of them), so
        that it calibrates a run's mean over every estimate."""
        return replace(self, n=self.n_estimates, mean=self.mean_all, std=self.std_all)

    @property
    def ratio(self) -> float:
        """m(Ω) / Ω, the flow's response (NaN-free: raises ModelError without an unflagged estimate)."""
        if self.n == 0:
            raise ModelError(f"no unflagged estimate among the {self.n_estimates} simulated at {self.omega:g} rad/s")
        return self.mean / self.omega

    @property
    def ratio_sem_rel(self) -> float:
        """The relative standard error of m(Ω) (1 with fewer than two unflagged estimates)."""
        if self.n < 2 or self.mean == 0:
            return 1.0
        return self.std / math.sqrt(self.n) / abs(self.mean)

    @property
    def uncertain_fraction(self) -> float:
        """The fraction of estimates less certain than the trust limit (0 without estimates)."""
        return self.uncertain / self.n_estimates if self.n_estimates else 0.0

    def to_json(self) -> dict:
        """A JSON-ready dict of the point."""
        return {"omega": self.omega, "n_transits": self.n_transits, "n_estimates": self.n_estimates,
                "n_unflagged": self.n, "mean_estimate": self.mean, "std": self.std,
                "mean_all": self.mean_all, "std_all": self.std_all,
                "uncertain_fraction": self.uncertain_fraction, "seconds": self.seconds,
                "shape_bursts": self.shape_n}


@dataclass(frozen=True)
class FlowSimulation:
    """A stated flow, ready to simulate at any Ω (module docstring).

    model: the :class:`~angvel.instrument.regress.runtime.OmegaModel` of the run; scene: the
    run's scene at the DAQ's rate with the stated ``[flow]`` (a flow about one axis);
    detector_scene: the scene whose detector tuning the run uses; preset: the run's fitter
    preset (its ``n_reparam`` parameterizations per burst); n_transits, seed: of every point;
    cache_dir: where points are kept (by scene, Ω, detector, model, preset, seed and angvel
    version; None: a temporary directory per point); workers: processes (None: all cores).
    Raises ParameterError for a flow of independent orbits or n_transits < 1.
    """

    model: object
    scene: Scene
    detector_scene: Scene
    preset: str
    n_transits: int = DEFAULT_TRANSITS
    seed: int = FLOW_SEED
    cache_dir: Path | None = None
    workers: int | None = None

    def __post_init__(self) -> None:
        if self.scene.flow.velocity.is_orbits:
            raise ParameterError(f"scene {self.scene.name!r} has no flow about one axis to simulate (flow.kind 'orbits')")
        if not (isinstance(self.n_transits, int) and self.n_transits >= 1):
            raise ParameterError(f"transits per simulated point must be an integer >= 1, got {self.n_transits!r}")

    @property
    def kind(self) -> str:
        """The flow's kind."""
        return self.scene.flow.velocity.kind

    @property
    def stated_omega(self) -> float:
        """The Ω at the probe the scene states (rad/s)."""
        return float(self.scene.flow.velocity.probe_omega)

    def scene_at(self, omega: float) -> Scene:
        """The stated flow with its Ω at the probe set to ``omega`` (rad/s)."""
        v = self.scene.flow.velocity
        scale = omega / v.probe_omega  # Ω₀ of a Rankine vortex whose core misses the probe differs from Ω(D)
        return replace(self.scene, flow=replace(self.scene.flow, velocity=replace(v, omega=float(v.omega) * scale)))

    def _key(self, scene: Scene) -> str:
        ident = getattr(self.model, "identity", {}) or {}
        blob = json.dumps({"scene": scene.content_hash(), "detector": self.detector_scene.content_hash(),
                           "model": ident.get("sha256"), "preset": self.preset, "n": self.n_transits,
                           "seed": self.seed, "version": __version__, "point": 4}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:20]

    def carry(self, omega: np.ndarray | float, R: np.ndarray | float) -> np.ndarray:
        """Estimates Ω̂ (rad/s) of particles at orbit radii R̂ (px) carried to the probe by this
        flow's law (:func:`carried_to_probe`), rad/s: the statistic the points average."""
        return carried_to_probe(self.scene.flow.velocity, omega, R)

    def point(self, omega: float) -> FlowPoint:
        """The simulated point at ``omega`` (rad/s > 0), from the cache when it is there.
        Raises ParameterError for a bad Ω, DatasetError or SceneError from the simulation."""
        if not (isinstance(omega, (int, float)) and math.isfinite(omega) and omega > 0):
            raise ParameterError(f"an angular velocity to simulate must be finite and > 0 rad/s, got {omega!r}")
        scene = self.scene_at(float(omega))
        key = self._key(scene)
        cached = self.cache_dir / f"flowpoint-{key}.json" if self.cache_dir is not None else None
        if cached is not None and cached.exists():
            try:
                return FlowPoint(**{**json.loads(cached.read_text()), "seconds": 0.0})
            except (ValueError, TypeError):
                pass  # an unreadable entry is simulated again and replaced
        t0 = time.perf_counter()
        if self.cache_dir is not None:
            self.cache_dir.mkdir(parents=True, exist_ok=True)
            point = self._simulate(scene, float(omega), self.cache_dir, key)
        else:
            with tempfile.TemporaryDirectory(prefix="angvel-flow-") as tmp:
                point = self._simulate(scene, float(omega), Path(tmp), key)
        point = replace(point, seconds=time.perf_counter() - t0)
        if cached is not None:
            d = asdict(point)
            d.pop("seconds")
            cached.write_text(json.dumps(d) + "\n")
        return point

    def _simulate(self, scene: Scene, omega: float, where: Path, key: str) -> FlowPoint:
        from angvel.instrument.regress.conditions import declared_conditions
        from angvel.instrument.regress.dataset import DatasetSpec, build_dataset, load_dataset
        from angvel.instrument.regress.runtime import FLAG_AMBIGUOUS
        from angvel.instrument.signal.features import FeatureSchema
        from angvel.instrument.signal.presets import get_preset

        schema = FeatureSchema.from_id(self.model.card["schema"])  # type: ignore[attr-defined]
        scene_file = where / f"flow-{key}.toml"
        det_file = where / f"detector-{key}.toml"
        scene_file.write_text(scene_toml(scene.to_dict()))
        det_file.write_text(scene_toml(self.detector_scene.to_dict()))
        spec = DatasetSpec(str(scene_file), self.n_transits, self.seed, 250, self.preset,
                           get_preset(self.preset).n_reparam, schema.version, detector_scene=str(det_file),
                           measured_flow=True)
        data = build_dataset(spec, where / f"flow-{key}.h5", workers=self.workers)
        ts = load_dataset(data)
        ids, first = np.unique(ts.burst, return_index=True)
        shape = FlowShape.of(ts.features[first], list(schema.names))  # the run check's reference
        # told what the flow's scene fixes, as the live run's model is (conditions.declared_conditions)
        est = self.model.estimate([ts.features[ts.burst == i] for i in ids],  # type: ignore[attr-defined]
                                  n_samples=[int(ts.core_samples[j]) for j in first],
                                  state=declared_conditions(scene))
        q = self.carry(np.array([e.omega for e in est], dtype=np.float64),
                       np.array([e.R for e in est], dtype=np.float64))
        ok = np.isfinite(q)
        good = q[ok & np.array([not e.flags for e in est], dtype=bool)]
        every = q[ok]
        uncertain = sum(1 for e in est if FLAG_AMBIGUOUS in e.flags)
        for p in (scene_file, det_file, data):
            p.unlink(missing_ok=True)  # the point is what is kept
        return FlowPoint(omega=omega, n_transits=self.n_transits, n_estimates=len(est), n=int(good.size),
                         mean=float(good.mean()) if good.size else 0.0,
                         std=float(good.std(ddof=1)) if good.size > 1 else 0.0, uncertain=int(uncertain),
                         mean_all=float(every.mean()) if every.size else 0.0,
                         std_all=float(every.std(ddof=1)) if every.size > 1 else 0.0,
                         **({} if shape is None else {"shape_names": shape.names, "shape_mean": shape.mean,
                                                      "shape_var": shape.var, "shape_n": shape.n}))


@dataclass(frozen=True)
class FlowCalibration:
    """The run's mean estimate inverted through simulated points of the stated flow.

    kind: the flow kind; mean_estimate: the run's mean unflagged estimate Ω̄ (rad/s); points:
    the simulated points in the order they were simulated; omega: the flow's Ω at the probe
    (rad/s); slope: dΩ/dΩ̄, the inverse slope of the line through the three points around the
    answer; u_sim: relative, the uncertainty of ``omega`` on that line (:func:`_line`);
    converged: the answer lies within the points the line was drawn through (else it is
    extrapolated, and says so); over_all: the statistic is the mean of every estimate (the
    points then hold it in ``n``, ``mean`` and ``std``), else of the unflagged ones.
    """

    kind: str
    mean_estimate: float
    points: tuple[FlowPoint, ...]
    omega: float
    slope: float
    u_sim: float
    converged: bool
    over_all: bool = False

    @property
    def note(self) -> str:
        """One line for the summary: what was simulated and what it gave."""
        per = self.points[0].n_transits
        return (f"the stated {self.kind} flow simulated at {', '.join(f'{p.omega:g}' for p in self.points)} rad/s "
                f"({len(self.points)} × {per} transits through the model): response slope dΩ̄/dΩ "
                f"{1.0 / self.slope:.3f}, the simulation's uncertainty ± {100 * self.u_sim:.2f} %"
                + ("" if self.converged else f" (NOT converged in {len(self.points)} points: extrapolated)"))

    def to_json(self) -> dict:
        """A JSON-ready dict of the calibration."""
        return {"kind": self.kind, "mean_estimate": self.mean_estimate, "omega": self.omega, "slope": self.slope,
                "u_sim_rel": self.u_sim, "converged": self.converged,
                "statistic": ("every estimate" if self.over_all else "unflagged estimates")
                + ", carried to the probe by the flow's law",
                "points": [p.to_json() for p in self.points]}


def _line(points: list[FlowPoint], mean: float) -> tuple[float, float, float]:
    """(Ω, dΩ/dΩ̄, σ_Ω) where the weighted straight line through ``points`` (weights 1/SE² of
    their mean estimates) equals ``mean``. σ_Ω is the inverse prediction's standard error,
    var = (s_c² + (Ω − Ω̄_w)²/Σw(Ω_i − Ω̄_w)²)/b², scaled by χ²/dof when the points scatter
    about the line more than their errors allow (the response is not straight there: the
    Birge ratio). s_c = Σ w_i SE_i / Σ w is the line's level error: every point simulates the
    same seed — the same particles, noise and geometry at another Ω — so their sampling errors
    move together, and the level is as uncertain as one point, not 1/√Σw as for independent
    points (over five simulation seeds of the bench's free vortex at 400 rad/s the answers
    spread by 0.68 % where 1/√Σw claimed 0.28–0.31 %). Raises ModelError when the line does
    not rise."""
    x = np.array([p.omega for p in points], dtype=np.float64)
    y = np.array([p.mean for p in points], dtype=np.float64)
    se = np.array([max(p.ratio_sem_rel * abs(p.mean), 1e-12) for p in points], dtype=np.float64)
    w = 1.0 / se ** 2
    xw, yw = float(np.sum(w * x) / w.sum()), float(np.sum(w * y) / w.sum())
    sxx = float(np.sum(w * (x - xw) ** 2))
    b = float(np.sum(w * (x - xw) * (y - yw)) / sxx) if sxx > 0 else 0.0
    if not b > 0:
        raise ModelError("the simulated response does not increase over "
                         + ", ".join(f"{p.omega:g} rad/s (mean estimate {p.mean:.1f})" for p in points)
                         + ": it cannot be inverted")
    omega = xw + (mean - yw) / b
    dof = len(points) - 2
    chi2 = float(np.sum(w * (y - (yw + b * (x - xw))) ** 2))
    birge = max(1.0, chi2 / dof) if dof > 0 else 1.0
    level = float(np.sum(w * se) / w.sum())
    var = birge * (level ** 2 + (omega - xw) ** 2 / sxx) / b ** 2
    return omega, 1.0 / b, math.sqrt(var)


def calibrate(mean_estimate: float, simulate: Callable[[float], FlowPoint], first: FlowPoint, kind: str,
              max_steps: int = MAX_STEPS, include_flagged: bool = False) -> FlowCalibration:
    """The Ω whose simulated mean estimate is ``mean_estimate`` (rad/s > 0), from the point
    ``first`` (module docstring); ``simulate(Ω)`` gives the point at Ω. ``include_flagged``:
    the run's mean is over every estimate, and so is the points' (:meth:`FlowPoint.over_all`).

    The answer is read on a weighted straight line through three points :data:`STEP` apart,
    Ω_c (1 − STEP), Ω_c, Ω_c (1 + STEP), centred where the first point's ratio m/Ω puts it (on
    the first point when that lies within STEP, so that it is reused); when the line puts the
    answer outside those three, they are centred on it again, until ``max_steps`` points are
    simulated. Raises ParameterError for a bad mean or ``max_steps`` < 3, ModelError when a
    point has no unflagged estimate or the response does not increase."""
    if not (isinstance(mean_estimate, (int, float)) and math.isfinite(mean_estimate) and mean_estimate > 0):
        raise ParameterError(f"the run's mean estimate must be finite and > 0 rad/s, got {mean_estimate!r}")
    if not (isinstance(max_steps, int) and max_steps >= 3):
        raise ParameterError(f"max_steps must be an integer >= 3 (a line and its scatter need three points), "
                             f"got {max_steps!r}")
    if include_flagged:
        first = first.over_all()
        simulate = (lambda raw: lambda omega: raw(omega).over_all())(simulate)
    points = [first]
    guess = mean_estimate / first.ratio
    centre = first.omega if abs(guess - first.omega) <= STEP * first.omega else round_significant(guess)
    while True:
        used: list[FlowPoint] = []
        for target in (centre * (1.0 - STEP), centre, centre * (1.0 + STEP)):
            have = [p for p in points if abs(p.omega - target) <= 0.2 * STEP * target]
            if not have and len(points) < max_steps:
                have = [simulate(round_significant(target))]
                points.extend(have)
            used.extend(have[:1])
        if len(used) < 2:
            raise ModelError(f"{max_steps} simulated points do not bracket the answer: it cannot be inverted")
        omega, slope, sd = _line(used, float(mean_estimate))
        if not (math.isfinite(omega) and omega > 0):
            raise ModelError(f"the simulated response puts the flow's Ω at {omega!r} rad/s: it cannot be inverted")
        inside = min(p.omega for p in used) <= omega <= max(p.omega for p in used)
        if inside or len(points) >= max_steps:
            break
        centre = round_significant(omega)
    return FlowCalibration(kind=kind, mean_estimate=float(mean_estimate), points=tuple(points), omega=float(omega),
                           slope=float(slope), u_sim=float(sd / omega), converged=bool(inside),
                           over_all=bool(include_flagged))
