"""How far the geometry of a probe lets a burst pin down the orbit (issue 14; paper Sec. 5, 6.1, 7).

Three measurements of a probe, each on noiseless bursts (no detector, no fit, no model):

- :func:`critical_radius` — R_c of paper Sec. 6.1 (Fig. 7): the orbit radius above which an
  arc through the pattern gives nearly the burst of its tangent line, so that R and Ω trade
  against each other at fixed tangent speed V = |Ω|·R.
- :func:`ambiguity_fraction` — paper Sec. 5 (Fig. 6): how often an orbit's burst has a
  near-twin from an orbit of a clearly different |Ω|. These discrete ambiguities lie beyond
  any local (Cramér–Rao) bound (:mod:`angvel.instrument.information`).
- :func:`direction_symmetry` and :func:`direction_twins` — whether the probe can tell a
  clockwise from a counter-clockwise orbit: a pattern with a mirror symmetry cannot.

Similarity of two bursts is always the normalized maximum cross-correlation of paper Eq. 2
(:func:`angvel.instrument.validate.xcorr.normalized_max_xcorr`): the bursts as sampled at the
scene's f_s, no mean removal, every lag; 1 means identical up to scale and shift in time.

``source`` everywhere is duck-typed: an object with ``.scene`` (a
:class:`~angvel.instrument.sim.scene.Scene`) and ``.clean_power(trajectory) -> (GridPass,
power)``, the noiseless collected power (px²) of the trajectory's pass over the grid, sampled
at ``scene.fs`` from the grid entry. :class:`~angvel.instrument.sim.simulator.Simulator`
satisfies it, and so does a multiplexed probe source; a ``clean_power_batch(orbits)`` method is
used when present (else orbits are simulated one by one), and a ``.field``
(:class:`~angvel.instrument.sim.field.BlurredField`) when present to find the lit region (else
the scene beam's blurred field is built).

Units: lengths px, time s, Ω rad/s (> 0 counter-clockwise), angles rad, speeds px/s.
Randomness only through a ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import scipy.fft
from scipy import optimize

from angvel.instrument.errors import ParameterError, TrajectoryError
from angvel.instrument.sim.beams import DARK_LEVEL, Beam
from angvel.instrument.sim.field import BlurredField, build_field
from angvel.instrument.sim.grid import Grid
from angvel.instrument.sim.sampler import OrbitSet, sample_orbits
from angvel.instrument.sim.scene import Scene
from angvel.instrument.sim.trajectory import ArcTrajectory, GridPass, LineTrajectory, Trajectory
from angvel.instrument.validate.xcorr import normalized_max_xcorr

#: Common points of :func:`critical_radius` are drawn where the blurred field g * I exceeds this
#: fraction of its peak: inside the bright part of the pattern, so that every arc and its
#: tangent cross the pattern there (the petals for the paper's beam; the dark core is excluded).
LIT_LEVEL = 0.1
#: Default orbit radii of :func:`critical_radius`, px: 24 values, geometric from 100 to 20 000.
DEFAULT_RADII = tuple(float(r) for r in np.geomspace(100.0, 20_000.0, 24))
#: Orbits drawn from the scene's training ranges to set the tangent speed V of
#: :func:`critical_radius` (V = the median of |Ω|·R over them).
SPEED_ORBITS = 4096
#: A pass whose arc misses the common point by more than this many samples' travel (V/f_s) is
#: not the arc through the point (the grid cut the circle into several passes).
_MISS_SAMPLES = 1.0
#: Leading and trailing samples below this fraction of a burst's own peak are dropped before
#: the batched correlations of :func:`ambiguity_fraction` (the dark approach to and retreat
#: from the pattern; by Cauchy–Schwarz they move Eq. 2 by at most ~√(n_dropped)·1e-6).
TRIM_LEVEL = 1e-6
#: Mirror correlations c ≥ 1 − SYMMETRY_TOL count as a mirror symmetry in
#: :func:`direction_symmetry`. Since I and its mirror image have the same norm,
#: ‖I − I∘M‖/‖I‖ = √(2(1 − c)): 1e-4 is an rms asymmetry of 1.4 % (1e-3 would be 4.5 %, which
#: a burst at the paper's noise, σ ≈ 0.2–2 % of its peak per sample, shows plainly). The
#: computation's floor is ~1e-15 for analytic beams; an ImageBeam of a symmetric pattern
#: sampled every 8 px off the pixel axes comes out at ~3e-5 (bilinear interpolation).
SYMMETRY_TOL = 1e-4
#: Worst examples kept by :func:`ambiguity_fraction`.
N_WORST = 5
#: Complex elements in one block of the batched cross-spectra (bounds memory: 32 MB of
#: complex128 for the product, 32 MB for its inverse transform).
_BLOCK_ELEMENTS = 1 << 21


class PowerSource(Protocol):
    """What the measurements need of a probe: the scene, and noiseless bursts of a trajectory."""

    scene: Scene

    def clean_power(self, trajectory: Trajectory) -> tuple[GridPass, np.ndarray]:
        """(pass over the grid, noiseless collected power in px² sampled at scene.fs)."""
        ...


# --- argument checks ---------------------------------------------------------------------------


def _threshold(value: Any, name: str = "threshold") -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(float(value)):
        raise ParameterError(f"{name} must be a finite number in (0, 1], got {value!r}")
    v = float(value)
    if not 0.0 < v <= 1.0:
        raise ParameterError(f"{name} must be in (0, 1], got {value!r}")
    return v


def _generator(rng: Any) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise ParameterError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return rng


def _orbit_set(value: Any, name: str) -> OrbitSet:
    if not isinstance(value, OrbitSet):
        raise ParameterError(f"{name} must be an OrbitSet, got {type(value).__name__}")
    if len(value) == 0:
        raise ParameterError(f"{name} is an empty OrbitSet: nothing to compare")
    return value


def _source(source: Any) -> Scene:
    scene = getattr(source, "scene", None)
    if not isinstance(scene, Scene) or not callable(getattr(source, "clean_power", None)):
        raise ParameterError(
            f"source must have a .scene (Scene) and a .clean_power(trajectory) method, got {type(source).__name__}"
        )
    return scene


# --- bursts ------------------------------------------------------------------------------------


def _bursts(source: Any, orbits: OrbitSet) -> list[np.ndarray]:
    """Noiseless bursts (px², float64) of ``orbits``; an orbit that never reaches the grid gives
    an empty array. Uses ``source.clean_power_batch`` when it has one."""
    batch = getattr(source, "clean_power_batch", None)
    if callable(batch):
        return [np.asarray(p, dtype=np.float64) for p in batch(orbits)]
    out = []
    for tr in orbits.trajectories():
        try:
            _, p = source.clean_power(tr)
        except TrajectoryError:
            p = np.empty(0)
        out.append(np.asarray(p, dtype=np.float64))
    return out


def _lit_field(source: Any) -> BlurredField:
    fld = getattr(source, "field", None)
    if isinstance(fld, BlurredField):
        return fld
    s = source.scene
    return build_field(s.beam, s.particle, s.grid)


def _orbit_dict(orbits: OrbitSet, k: int) -> dict:
    return {"R": float(orbits.R[k]), "D": float(orbits.D[k]), "phi": float(orbits.phi[k]), "omega": float(orbits.omega[k])}


# --- 1. the critical radius (Sec. 6.1, Fig. 7) -------------------------------------------------


@dataclass(frozen=True, eq=False)
class CriticalRadius:
    """R_c of a probe (paper Sec. 6.1, Fig. 7), from :func:`critical_radius`.

    threshold: the R_xy level that defines R_c (paper: 0.98); speed: V, the common tangent speed
    of every arc and line, px/s; radii: the orbit radii R tried, px, increasing;
    x, y: the common points, px (beam frame); heading: the direction of travel there, rad;
    rxy: (n_points, n_radii) Eq. 2 correlation of each arc's burst with its tangent's (the
    curves of Fig. 7b); through_point: same shape, False where the simulator's pass of that arc
    over the grid is not the one through the common point (the grid cut the circle; that R is
    left out of the point's R_c); point_Rc: R_c of each point, px, or None when R_xy never
    stays ≥ threshold up to the largest radius; point_reasons: "" or why a point has no R_c, or
    that its R_c is only an upper bound (R_xy ≥ threshold already at the smallest radius: R_c
    is then reported as radii[0]); median: the probe's R_c, the median of point_Rc over the
    points that have one, px (None, with ``reason``, when no point has one);
    n_unresolved, n_below_grid: how many points have no R_c, or only the upper bound radii[0].
    """

    threshold: float
    speed: float
    radii: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    rxy: np.ndarray
    through_point: np.ndarray
    point_Rc: tuple[float | None, ...]
    point_reasons: tuple[str, ...]
    median: float | None
    n_unresolved: int
    n_below_grid: int
    reason: str = ""

    @property
    def n_points(self) -> int:
        """Number of common points."""
        return int(self.x.size)

    def to_json(self) -> dict:
        """A JSON-ready dict (lists of floats; None for a missing R_c)."""
        return {
            "median": self.median,
            "threshold": self.threshold,
            "speed": self.speed,
            "n_points": self.n_points,
            "n_unresolved": self.n_unresolved,
            "n_below_grid": self.n_below_grid,
            "reason": self.reason,
            "radii": [float(r) for r in self.radii],
            "points": [
                {"x": float(self.x[k]), "y": float(self.y[k]), "heading": float(self.heading[k]),
                 "Rc": self.point_Rc[k], "reason": self.point_reasons[k],
                 "rxy": [float(v) for v in self.rxy[k]],
                 "through_point": [bool(v) for v in self.through_point[k]]}
                for k in range(self.n_points)
            ],
        }


def _radii(radii: Any) -> np.ndarray:
    if radii is None:
        return np.array(DEFAULT_RADII, dtype=np.float64)
    try:
        r = np.array(radii, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(f"radii must be a sequence of orbit radii in px, got {radii!r}") from None
    if r.ndim != 1 or r.size < 2:
        raise ParameterError(f"radii must be a 1-D sequence of at least 2 radii, got {radii!r}")
    if not np.all(np.isfinite(r)) or np.any(r <= 0):
        raise ParameterError(f"radii must be finite and > 0 px, got {radii!r}")
    if np.any(np.diff(r) <= 0):
        raise ParameterError(f"radii must be strictly increasing, got {radii!r}")
    return r


def tangent_speed(scene: Scene, rng: np.random.Generator, n: int = SPEED_ORBITS) -> float:
    """V, px/s: the median of |Ω|·R over ``n`` orbits drawn from ``scene``'s training ranges
    with ``rng`` — a tangent speed typical of the scene, so that the bursts of
    :func:`critical_radius` are as finely sampled at f_s as the scene's own. (The shape of a
    burst along its path does not depend on V; V only sets the samples per px, V/f_s px apart.)
    Raises ParameterError for a non-Generator rng or n < 1; SceneError if the training ranges
    admit no orbit."""
    _generator(rng)
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 1:
        raise ParameterError(f"n must be an integer >= 1, got {n!r}")
    orbits = sample_orbits(scene, int(n), rng)
    return float(np.median(np.abs(orbits.omega) * orbits.R))


def _arc_through(trajectory: ArcTrajectory, gp: GridPass, x: float, y: float, tol: float) -> bool:
    """Whether the pass ``gp`` of a counter-clockwise arc reaches the point (x, y) within tol px."""
    if gp.full_orbit:
        return True
    cx, cy = trajectory.centre
    theta = math.atan2(y - cy, x - cx)
    swept = abs(trajectory.omega) * gp.duration
    into = (theta - gp.start) % (2.0 * math.pi)
    slack = tol / trajectory.R
    return into <= swept + slack or into >= 2.0 * math.pi - slack


def _rc_of_curve(radii: np.ndarray, rxy: np.ndarray, usable: np.ndarray, threshold: float) -> tuple[float | None, str, bool]:
    """(R_c px or None, reason, below_grid) of one point's curve R_xy(R): the smallest R from
    which R_xy stays ≥ threshold, linear in R_xy between grid values in log R."""
    r, v = radii[usable], rxy[usable]
    if r.size == 0:
        return None, "no arc of the grid's radii passes through the point on its pass over the grid", False
    low = np.flatnonzero(v < threshold)
    if low.size == 0:
        return float(r[0]), f"R_xy >= {threshold:g} already at R = {r[0]:.4g} px: R_c is at most that", True
    k = int(low[-1])
    if k == r.size - 1:
        return None, (f"R_xy = {v[-1]:.4f} < {threshold:g} at the largest radius R = {r[-1]:.4g} px: "
                      "R_c lies beyond the grid of radii"), False
    f = (threshold - v[k]) / (v[k + 1] - v[k])
    return float(math.exp(math.log(r[k]) + f * (math.log(r[k + 1]) - math.log(r[k])))), "", False


def critical_radius(
    source: Any,
    rng: np.random.Generator,
    n_points: int = 16,
    radii: Any = None,
    threshold: float = 0.98,
    *,
    speed: float | None = None,
) -> CriticalRadius:
    """R_c of the probe of ``source`` (paper Sec. 6.1, Fig. 7), px.

    For each of ``n_points`` common points p — drawn with ``rng`` uniformly in area over the
    lit region, the pixels where the blurred field g * I exceeds LIT_LEVEL = 10 % of its peak
    (plus a uniform sub-pixel offset) — and a heading h uniform in [0, 2π), every orbit radius
    R of ``radii`` (default DEFAULT_RADII, 100 … 20 000 px, 24 values) gives the
    counter-clockwise arc of radius R through p with velocity V·(cos h, sin h) there
    (:meth:`ArcTrajectory.through_point`, Ω = V/R; the clockwise arcs need no separate draw: a
    clockwise arc with heading h is a counter-clockwise one with heading h + π run backwards,
    which leaves Eq. 2 unchanged), and the tangent line through p (R → ∞,
    :class:`LineTrajectory`) with the same V. R_xy(R) is Eq. 2 between the arc's noiseless
    burst and the line's, each the full pass over the grid. A point's R_c is the smallest R
    from which R_xy stays ≥ ``threshold``, interpolated linearly in R_xy against log R between
    the grid values that bracket the last crossing; the probe's R_c is the median over the
    points that have one. Points whose R_xy is still below the threshold at the largest radius
    are counted (``n_unresolved``) with the reason and left out of the median.

    V: ``speed`` px/s if given, else :func:`tangent_speed` (the median |Ω|·R of SPEED_ORBITS
    orbits of the scene's training ranges, drawn with ``rng`` before the points). The paper
    writes V = 2πRΩ and V = Ω/(2πR); the tangent speed of an arc is |Ω|·R, used here.

    Raises ParameterError for a source without .scene/.clean_power, a non-Generator rng,
    n_points < 1, radii not 1-D, positive, finite and strictly increasing (≥ 2 values),
    threshold outside (0, 1], speed ≤ 0, or a field dark over the grid; SceneError if speed is
    None and the scene's training ranges admit no orbit; TrajectoryError if a burst would be
    too long for the source (its max_samples).
    """
    scene = _source(source)
    _generator(rng)
    if isinstance(n_points, bool) or not isinstance(n_points, numbers.Integral) or n_points < 1:
        raise ParameterError(f"n_points must be an integer >= 1, got {n_points!r}")
    r_grid = _radii(radii)
    thr = _threshold(threshold)
    if speed is None:
        V = tangent_speed(scene, rng)
    else:
        if isinstance(speed, bool) or not isinstance(speed, numbers.Real) or not math.isfinite(speed) or speed <= 0:
            raise ParameterError(f"speed must be a finite tangent speed > 0 px/s, got {speed!r}")
        V = float(speed)

    fld = _lit_field(source)
    if not fld.peak > 0.0:
        raise ParameterError("the source's blurred field is dark over the grid: no lit region for common points")
    rows, cols = np.nonzero(fld.values > LIT_LEVEL * fld.peak)
    pick = rng.integers(0, rows.size, size=int(n_points))
    jitter = rng.uniform(-0.5, 0.5, size=(2, int(n_points)))
    px, py = scene.grid.to_beam_frame(rows[pick] + jitter[0], cols[pick] + jitter[1])
    px = np.clip(px, -scene.grid.half_width, scene.grid.half_width)
    py = np.clip(py, -scene.grid.half_height, scene.grid.half_height)
    heading = rng.uniform(0.0, 2.0 * math.pi, size=int(n_points))

    tol = _MISS_SAMPLES * V / scene.fs
    rxy = np.zeros((int(n_points), r_grid.size))
    usable = np.zeros_like(rxy, dtype=bool)
    point_rc: list[float | None] = []
    reasons: list[str] = []
    below = 0
    for k in range(int(n_points)):
        x, y, h = float(px[k]), float(py[k]), float(heading[k])
        _, line = source.clean_power(LineTrajectory(x, y, h, V))
        for j, R in enumerate(r_grid):
            arc = ArcTrajectory.through_point(x, y, h, V, float(R))
            gp, power = source.clean_power(arc)
            usable[k, j] = _arc_through(arc, gp, x, y, tol)
            if np.any(power) and np.any(line):
                rxy[k, j] = normalized_max_xcorr(power, line)
            else:
                usable[k, j] = False
        rc, why, at_bottom = _rc_of_curve(r_grid, rxy[k], usable[k], thr)
        point_rc.append(rc)
        reasons.append(why)
        below += int(at_bottom)
    resolved = [v for v in point_rc if v is not None]
    n_unresolved = len(point_rc) - len(resolved)
    if resolved:
        median: float | None = float(np.median(resolved))
        reason = "" if n_unresolved == 0 else (
            f"{n_unresolved} of {n_points} points never reach R_xy >= {thr:g} up to R = {r_grid[-1]:.4g} px; "
            "the median is over the rest")
    else:
        median = None
        reason = (f"no point reaches R_xy >= {thr:g} up to R = {r_grid[-1]:.4g} px: R_c lies beyond the grid "
                  "of radii")
    return CriticalRadius(
        threshold=thr, speed=V, radii=r_grid, x=np.asarray(px, dtype=np.float64), y=np.asarray(py, dtype=np.float64),
        heading=heading, rxy=rxy, through_point=usable, point_Rc=tuple(point_rc), point_reasons=tuple(reasons),
        median=median, n_unresolved=n_unresolved, n_below_grid=below, reason=reason,
    )


# --- 2. near-twin bursts of different |Ω| (Sec. 5, Fig. 6) ---------------------------------------


@dataclass(frozen=True)
class AmbiguityExample:
    """One near-twin: a test orbit, the library orbit whose burst matches it best among those of
    a clearly different |Ω|, and their Eq. 2 correlation. Orbits as dicts R, D (px), phi (rad),
    omega (rad/s)."""

    test: dict
    twin: dict
    correlation: float

    def to_json(self) -> dict:
        """A JSON-ready dict."""
        return {"test": dict(self.test), "twin": dict(self.twin), "correlation": self.correlation}


@dataclass(frozen=True, eq=False)
class Ambiguity:
    """How often a burst has a near-twin of a clearly different |Ω| (paper Sec. 5, Fig. 6),
    from :func:`ambiguity_fraction`.

    threshold: Eq. 2 level of a near-twin; omega_gap: a library orbit is a candidate twin of a
    test orbit when ||Ω_lib| − |Ω_test|| > omega_gap·|Ω_test|; fraction: count / n_test, the
    fraction of the usable test orbits that have a near-twin; n_test, n_library: usable orbits
    (those whose burst has light: peak above DARK_LEVEL of the brightest burst of both sets);
    skipped_test, skipped_library: how many were dark or never on the grid;
    max_correlation: per test orbit (in the order given), the largest Eq. 2 correlation with a
    candidate twin (0.0 where the orbit was skipped or has no candidate, see ``twin_index``);
    twin_index: the library index of that best candidate, −1 if none; used: which test orbits
    were usable; worst: up to N_WORST test orbits with the highest max_correlation, best first.
    """

    threshold: float
    omega_gap: float
    fraction: float
    count: int
    n_test: int
    n_library: int
    skipped_test: int
    skipped_library: int
    max_correlation: np.ndarray
    twin_index: np.ndarray
    used: np.ndarray
    worst: tuple[AmbiguityExample, ...]

    def to_json(self) -> dict:
        """A JSON-ready dict (per-test max correlations as a list; None where no candidate)."""
        return {
            "fraction": self.fraction,
            "count": self.count,
            "threshold": self.threshold,
            "omega_gap": self.omega_gap,
            "n_test": self.n_test,
            "n_library": self.n_library,
            "skipped_test": self.skipped_test,
            "skipped_library": self.skipped_library,
            "max_correlation": [float(c) if i >= 0 else None for c, i in zip(self.max_correlation, self.twin_index)],
            "worst": [w.to_json() for w in self.worst],
        }


def _trim(p: np.ndarray) -> np.ndarray:
    """The burst without its leading and trailing samples below TRIM_LEVEL of its peak."""
    lit = np.flatnonzero(p > TRIM_LEVEL * p.max())
    return p[lit[0] : lit[-1] + 1]


def _length_classes(lengths: np.ndarray) -> list[np.ndarray]:
    """Indices grouped by ⌈log2 length⌉ (so a class pads its bursts by less than 2×)."""
    c = np.ceil(np.log2(np.maximum(lengths, 1))).astype(np.int64)
    return [np.flatnonzero(c == v) for v in np.unique(c)]


def _padded(bursts: list[np.ndarray], idx: np.ndarray) -> np.ndarray:
    width = max(bursts[i].size for i in idx)
    out = np.zeros((idx.size, width))
    for row, i in enumerate(idx):
        out[row, : bursts[i].size] = bursts[i]
    return out


def best_twins(
    test: list[np.ndarray],
    library: list[np.ndarray],
    candidate: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """For each test burst, the largest Eq. 2 correlation with a library burst among the
    candidates, and that burst's index (−1 and 0.0 when a test burst has no candidate).

    test, library: non-empty lists of 1-D bursts with some light (not all zero); candidate:
    ``candidate(t_idx, l_idx) -> bool array (len(t_idx), len(l_idx))``, which pairs count.
    Batched FFT cross-correlation: bursts grouped by length class (⌈log2 n⌉), each pair of
    classes zero-padded to an FFT length ≥ n_t + n_l − 1 (no wrap-around: every lag of Eq. 2 is
    seen), cross-spectra formed in blocks of at most 2^21 complex elements (memory bounded),
    max over lags divided by the norms √(Σx²)·√(Σy²). Agrees with
    :func:`~angvel.instrument.validate.xcorr.normalized_max_xcorr` to rounding (~1e-13).
    """
    t_len = np.array([b.size for b in test])
    l_len = np.array([b.size for b in library])
    t_norm = np.array([math.sqrt(float(np.dot(b, b))) for b in test])
    l_norm = np.array([math.sqrt(float(np.dot(b, b))) for b in library])
    best = np.zeros(len(test))
    where = np.full(len(test), -1, dtype=np.int64)
    for t_cls in _length_classes(t_len):
        for l_cls in _length_classes(l_len):
            n = scipy.fft.next_fast_len(int(t_len[t_cls].max() + l_len[l_cls].max() - 1), real=True)
            half = n // 2 + 1
            n_lib = int(max(1, min(l_cls.size, _BLOCK_ELEMENTS // (half * 8))))
            for a in range(0, l_cls.size, n_lib):
                l_idx = l_cls[a : a + n_lib]
                F_l = np.conj(scipy.fft.rfft(_padded(library, l_idx), n=n, axis=-1))
                n_test = int(max(1, min(t_cls.size, _BLOCK_ELEMENTS // (half * l_idx.size))))
                for b in range(0, t_cls.size, n_test):
                    t_idx = t_cls[b : b + n_test]
                    ok = np.asarray(candidate(t_idx, l_idx), dtype=bool)
                    if not ok.any():
                        continue
                    F_t = scipy.fft.rfft(_padded(test, t_idx), n=n, axis=-1)
                    xc = scipy.fft.irfft(F_t[:, None, :] * F_l[None, :, :], n=n, axis=-1)
                    peak = xc.max(axis=-1) / (t_norm[t_idx, None] * l_norm[None, l_idx])
                    peak = np.where(ok, peak, -np.inf)
                    j = np.argmax(peak, axis=1)
                    val = peak[np.arange(t_idx.size), j]
                    better = val > np.where(where[t_idx] >= 0, best[t_idx], -np.inf)
                    best[t_idx[better]] = val[better]
                    where[t_idx[better]] = l_idx[j[better]]
    return best, where


def ambiguity_fraction(
    source: Any,
    test: OrbitSet,
    library: OrbitSet,
    omega_gap: float = 0.2,
    threshold: float = 0.98,
) -> Ambiguity:
    """The fraction of ``test`` orbits whose noiseless burst has a near-twin in ``library``
    (paper Sec. 5, Fig. 6): a library burst with Eq. 2 correlation ≥ ``threshold`` from an orbit
    whose |Ω| differs by more than ``omega_gap`` relative to the test orbit's,
    ||Ω_lib| − |Ω_test|| > omega_gap·|Ω_test| (the sign of Ω, the direction, is left to
    :func:`direction_twins`).

    Such twins are discrete ambiguities: orbits far apart in (Ω, R, D, φ) with nearly the same
    burst. They lie beyond any local Cramér–Rao bound
    (:mod:`angvel.instrument.information`), which only measures the likelihood's curvature at
    the true orbit; a regressor shown such a burst may return either |Ω|.

    Bursts are compared as sampled (same f_s; Eq. 2 takes care of the lag), without their dark
    leading and trailing samples (below TRIM_LEVEL of the burst's peak). Orbits whose burst is
    dark (peak ≤ DARK_LEVEL × the brightest burst of both sets) or that never reach the grid
    are skipped and counted. ``library`` is meant to be an independent draw (e.g.
    :func:`~angvel.instrument.sim.sampler.sample_orbits` with another generator); passing the
    test set itself is allowed: an orbit is never its own twin (its |Ω| does not differ).
    Cost: one batched FFT correlation per pair (:func:`best_twins`).

    Raises ParameterError for a bad source, a test or library that is not a non-empty OrbitSet
    or has no usable burst, omega_gap ≤ 0 or not finite, threshold outside (0, 1].
    """
    _source(source)
    test = _orbit_set(test, "test")
    library = _orbit_set(library, "library")
    if isinstance(omega_gap, bool) or not isinstance(omega_gap, numbers.Real) or not math.isfinite(omega_gap) \
            or omega_gap <= 0:
        raise ParameterError(f"omega_gap must be a finite relative |Ω| difference > 0, got {omega_gap!r}")
    gap = float(omega_gap)
    thr = _threshold(threshold)

    t_raw = _bursts(source, test)
    l_raw = _bursts(source, library)
    brightest = max(float(p.max()) if p.size else 0.0 for p in t_raw + l_raw)
    dark = DARK_LEVEL * brightest

    def usable(bursts: list[np.ndarray]) -> np.ndarray:
        return np.array([p.size > 0 and float(p.max()) > dark for p in bursts], dtype=bool)

    t_ok, l_ok = usable(t_raw), usable(l_raw)
    if not t_ok.any():
        raise ParameterError("test: no orbit gives a burst with light (all dark or off the grid)")
    if not l_ok.any():
        raise ParameterError("library: no orbit gives a burst with light (all dark or off the grid)")
    t_use, l_use = np.flatnonzero(t_ok), np.flatnonzero(l_ok)
    t_b = [_trim(t_raw[i]) for i in t_use]
    l_b = [_trim(l_raw[i]) for i in l_use]
    t_om = np.abs(test.omega[t_use])
    l_om = np.abs(library.omega[l_use])

    def candidate(ti: np.ndarray, li: np.ndarray) -> np.ndarray:
        return np.abs(l_om[None, li] - t_om[ti, None]) > gap * t_om[ti, None]

    best, where = best_twins(t_b, l_b, candidate)
    max_corr = np.zeros(len(test))
    twin = np.full(len(test), -1, dtype=np.int64)
    has = where >= 0
    max_corr[t_use[has]] = best[has]
    twin[t_use[has]] = l_use[where[has]]
    is_twin = has & (best >= thr)
    count = int(is_twin.sum())
    order = np.argsort(-np.where(twin >= 0, max_corr, -np.inf), kind="stable")
    worst = tuple(
        AmbiguityExample(_orbit_dict(test, int(k)), _orbit_dict(library, int(twin[k])), float(max_corr[k]))
        for k in order[:N_WORST] if twin[k] >= 0
    )
    return Ambiguity(
        threshold=thr, omega_gap=gap, fraction=count / t_use.size, count=count, n_test=int(t_use.size),
        n_library=int(l_use.size), skipped_test=int((~t_ok).sum()), skipped_library=int((~l_ok).sum()),
        max_correlation=max_corr, twin_index=twin, used=t_ok, worst=worst,
    )


# --- 3. clockwise or counter-clockwise? -----------------------------------------------------------


@dataclass(frozen=True, eq=False)
class DirectionSymmetry:
    """Whether a probe can tell a clockwise from a counter-clockwise orbit, from
    :func:`direction_symmetry`.

    axis_angle: α of the best mirror axis, rad in [0, π) (counter-clockwise from +x); centre:
    (x, y) px, the intensity centroid the axis passes through; correlation: c, the normalized
    correlation of I with I reflected about that axis (1 = mirror-symmetric); asymmetry:
    √(2(1 − c)) = ‖I − I∘M‖/‖I‖, the relative rms difference between the pattern and its best
    mirror image; tol: the tolerance on 1 − c (SYMMETRY_TOL); distinguishable: c < 1 − tol;
    reason: why, in words;
    radius: px, the disc about the centre over which I was compared; scan_angles,
    scan_correlations: the correlation at every sampled axis angle (for a figure).
    """

    axis_angle: float
    centre: tuple[float, float]
    correlation: float
    asymmetry: float
    tol: float
    distinguishable: bool
    reason: str
    radius: float
    scan_angles: np.ndarray
    scan_correlations: np.ndarray

    def reflect(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Beam-frame points (px) mirrored through the best axis."""
        return _reflect(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64), self.centre, self.axis_angle)

    def to_json(self) -> dict:
        """A JSON-ready dict (the scan left out: it is for figures)."""
        return {
            "distinguishable": self.distinguishable,
            "axis_angle": self.axis_angle,
            "centre": list(self.centre),
            "correlation": self.correlation,
            "asymmetry": self.asymmetry,
            "tol": self.tol,
            "radius": self.radius,
            "reason": self.reason,
        }


def _reflect(x: np.ndarray, y: np.ndarray, centre: tuple[float, float], alpha: float) -> tuple[np.ndarray, np.ndarray]:
    c2, s2 = math.cos(2.0 * alpha), math.sin(2.0 * alpha)
    u, v = x - centre[0], y - centre[1]
    return centre[0] + c2 * u + s2 * v, centre[1] + s2 * u - c2 * v


def _mirror_spectrum(beam: Beam, centre: tuple[float, float], radius: float, n_rho: int, n_phi: int) -> np.ndarray:
    """G_k = Σ_ρ w_ρ F_ρ(k)² / (n_phi · Σ_ρ w_ρ Σ_φ I²), k = 0 … n_phi/2, with F_ρ the DFT over φ
    of I on the ring ρ (ρ_j = (j + ½)Δρ about ``centre``, n_phi angles) and w_ρ = ρΔρ. The
    mirror correlation about the axis at α is then C(2α) with C(β) = Σ_k G_k e^{ikβ} over the
    full (Hermitian) spectrum: the ring-weighted angular autoconvolution of I, a trigonometric
    polynomial in β."""
    drho = radius / n_rho
    rho = (np.arange(n_rho) + 0.5) * drho
    phi = 2.0 * math.pi * np.arange(n_phi) / n_phi
    G = np.zeros(n_phi // 2 + 1, dtype=np.complex128)
    norm = 0.0
    for a in range(0, n_rho, 64):
        r = rho[a : a + 64, None]
        I_ring = beam.intensity(centre[0] + r * np.cos(phi)[None, :], centre[1] + r * np.sin(phi)[None, :])
        F = scipy.fft.rfft(I_ring, axis=-1)
        w = r[:, 0] * drho
        G += np.sum(w[:, None] * F * F, axis=0)
        norm += float(np.sum(w * np.sum(I_ring * I_ring, axis=1)))
    return G / (n_phi * norm)


def _trig(G: np.ndarray, n_phi: int, beta: float) -> float:
    """Σ_k G_k e^{ikβ} over the full spectrum of a real sequence (G from rfft, n_phi even)."""
    k = np.arange(G.size)
    weight = np.where((k == 0) | (k == n_phi // 2), 1.0, 2.0)
    return float(np.sum(weight * (G * np.exp(1j * k * beta)).real))


def direction_symmetry(beam: Beam, grid: Grid, tol: float = SYMMETRY_TOL) -> DirectionSymmetry:
    """Can the probe tell clockwise from counter-clockwise? (paper Sec. 5, end; Sec. 7.)

    The clockwise burst of an orbit is the counter-clockwise burst of the same circle reversed
    in time. If the pattern has a mirror symmetry, I(M_α x) = I(x) for the reflection M_α about
    some axis, the mirror image of an orbit is an orbit of the other direction with exactly the
    same burst, so no estimator can tell the direction. Any mirror symmetry of a bounded pattern
    fixes its intensity centroid (glide reflections are impossible: their square is a
    translation), so only axes through the centroid are tried. The particle's round blur keeps
    any mirror symmetry, so "not distinguishable" carries over exactly to the bursts;
    "distinguishable" is measured on I and the blur can only weaken it (see
    :func:`direction_twins` for the bursts themselves). Note that any coherent sum of LG modes
    with real amplitudes (relative phases 0 or π) is mirror-symmetric about the x axis, whatever
    its weights and l's: f(ρ, −φ) = f(ρ, φ)* so |f|² is even in φ; more generally
    Σ_k a_k e^{iα_k} LG^{l_k} is symmetric about the axis at γ whenever 2α_k + 2l_kγ is the same
    for every mode (mod 2π). It takes non-trivial phases to break the mirror.

    Method: the centroid of I on the grid's pixel centres; I on a polar grid about it (rings
    1 px apart, ≥ 2π·radius samples per ring, a power of 2 ≥ 1024) over the disc of radius =
    min(beam.extent(), distance from the centroid to the farthest grid corner); the reflection
    about the axis at α maps (ρ, φ) to (ρ, 2α − φ), so the correlation
    c(α) = ∫ I(ρ,φ) I(ρ,2α−φ) ρdρdφ / ∫ I² ρdρdφ is an angular autoconvolution, computed for all
    α at once with one FFT per ring (α step π/n_φ) and refined near the best sample as a
    trigonometric polynomial (bounded Brent search). distinguishable = c < 1 − tol.

    Raises ParameterError for tol outside (0, 1) or a beam that is dark over the grid.
    """
    if isinstance(tol, bool) or not isinstance(tol, numbers.Real) or not 0.0 < float(tol) < 1.0:
        raise ParameterError(f"tol must be in (0, 1), got {tol!r}")
    x, y = grid.pixel_centres()
    I = beam.intensity(x[None, :], y[:, None])
    total = float(I.sum())
    if not total > 0.0:
        raise ParameterError(f"beam {beam.describe().get('kind')!r} is dark over the grid: no pattern to mirror")
    centre = (float((I.sum(axis=0) * x).sum() / total), float((I.sum(axis=1) * y).sum() / total))
    corner = max(math.hypot(cx - centre[0], cy - centre[1]) for cx in (x[0], x[-1]) for cy in (y[0], y[-1]))
    radius = float(min(beam.extent(), corner))
    n_rho = max(16, int(math.ceil(radius)))
    n_phi = max(1024, 1 << int(math.ceil(math.log2(2.0 * math.pi * radius))))
    G = _mirror_spectrum(beam, centre, radius, n_rho, n_phi)
    scan = scipy.fft.irfft(G, n=n_phi) * n_phi  # C(β_j), β_j = 2πj/n_phi
    angles = math.pi * np.arange(n_phi) / n_phi  # α = β/2
    j = int(np.argmax(scan))
    step = 2.0 * math.pi / n_phi
    res = optimize.minimize_scalar(lambda b: -_trig(G, n_phi, b), bounds=(j * step - step, j * step + step),
                                   method="bounded", options={"xatol": 1e-10})
    beta, corr = (float(res.x), -float(res.fun)) if -float(res.fun) > scan[j] else (j * step, float(scan[j]))
    alpha = (0.5 * beta) % math.pi
    corr = float(min(corr, 1.0))
    distinguishable = corr < 1.0 - float(tol)
    if distinguishable:
        reason = (f"no mirror symmetry: the best axis (α = {alpha:.4f} rad through ({centre[0]:.2f}, {centre[1]:.2f}) px) "
                  f"correlates {corr:.6f} < 1 − {tol:g} (rms asymmetry {100 * math.sqrt(2 * (1 - corr)):.2g} %); "
                  "a clockwise orbit's burst is not the mirror image of a counter-clockwise one")
    else:
        reason = (f"mirror-symmetric about the axis α = {alpha:.4f} rad through ({centre[0]:.2f}, {centre[1]:.2f}) px "
                  f"(correlation {corr:.6f} ≥ 1 − {tol:g}): the mirrored orbit, of the other direction, gives the "
                  "same burst")
    return DirectionSymmetry(
        axis_angle=float(alpha), centre=centre, correlation=corr, asymmetry=math.sqrt(2.0 * (1.0 - corr)),
        tol=float(tol), distinguishable=bool(distinguishable),
        reason=reason, radius=radius, scan_angles=angles, scan_correlations=np.asarray(scan, dtype=np.float64),
    )


@dataclass(frozen=True, eq=False)
class DirectionTwins:
    """The empirical direction check of :func:`direction_twins`.

    axis_angle, centre: the mirror axis used (rad, px); threshold: Eq. 2 level of a twin;
    correlations: per test orbit, Eq. 2 between its burst reversed in time and the burst of
    its mirror orbit in the original direction (0.0 where ``used`` is False: a dark burst or an
    orbit off the grid); fraction, count: test orbits with correlation ≥ threshold, of the
    n_used usable ones.
    """

    axis_angle: float
    centre: tuple[float, float]
    threshold: float
    correlations: np.ndarray
    used: np.ndarray
    fraction: float
    count: int

    @property
    def n_used(self) -> int:
        """Usable test orbits."""
        return int(self.used.sum())

    def to_json(self) -> dict:
        """A JSON-ready dict (None for skipped orbits)."""
        return {
            "axis_angle": self.axis_angle,
            "centre": list(self.centre),
            "threshold": self.threshold,
            "fraction": self.fraction,
            "count": self.count,
            "n_used": self.n_used,
            "correlations": [float(c) if u else None for c, u in zip(self.correlations, self.used)],
        }


def mirrored_orbits(orbits: OrbitSet, centre: tuple[float, float], axis_angle: float) -> OrbitSet:
    """The orbits with their centres mirrored through the axis at ``axis_angle`` (rad) through
    ``centre`` (px), R and Ω (sign included) kept: the mirror image of each orbit traversed
    in the original sense, i.e. the mirror of the orbit of the other direction."""
    cx, cy = orbits.D * np.cos(orbits.phi), orbits.D * np.sin(orbits.phi)
    mx, my = _reflect(cx, cy, centre, axis_angle)
    return OrbitSet(R=orbits.R.copy(), D=np.hypot(mx, my), phi=np.arctan2(my, mx), omega=orbits.omega.copy())


def direction_twins(
    source: Any,
    test: OrbitSet,
    threshold: float = 0.98,
    symmetry: DirectionSymmetry | None = None,
) -> DirectionTwins:
    """For each test orbit, Eq. 2 between its burst reversed in time (= the burst of the same
    circle run the other way) and the burst of the orbit mirrored through the best mirror axis
    (:func:`direction_symmetry` of the scene's beam and grid, or ``symmetry``) run in the
    original direction (:func:`mirrored_orbits`). For a mirror-symmetric beam these are the
    same burst up to the sampling phase, so the correlations are ≈ 1: the direction cannot be
    told. Returns the correlations and the fraction ≥ ``threshold``.

    Raises ParameterError for a bad source, an empty or non-OrbitSet test, threshold outside
    (0, 1], or a test set without any burst with light.
    """
    scene = _source(source)
    test = _orbit_set(test, "test")
    thr = _threshold(threshold)
    sym = symmetry if symmetry is not None else direction_symmetry(scene.beam, scene.grid)
    if not isinstance(sym, DirectionSymmetry):
        raise ParameterError(f"symmetry must be a DirectionSymmetry, got {type(sym).__name__}")
    own = _bursts(source, test)
    mirror = _bursts(source, mirrored_orbits(test, sym.centre, sym.axis_angle))
    brightest = max(float(p.max()) if p.size else 0.0 for p in own + mirror)
    corr = np.zeros(len(test))
    used = np.zeros(len(test), dtype=bool)
    for k, (a, b) in enumerate(zip(own, mirror)):
        if a.size and b.size and a.max() > DARK_LEVEL * brightest and b.max() > DARK_LEVEL * brightest:
            corr[k] = normalized_max_xcorr(a[::-1], b)
            used[k] = True
    if not used.any():
        raise ParameterError("test: no orbit gives a burst with light (all dark or off the grid)")
    count = int(np.sum(used & (corr >= thr)))
    return DirectionTwins(axis_angle=sym.axis_angle, centre=sym.centre, threshold=thr, correlations=corr, used=used,
                          fraction=count / int(used.sum()), count=count)
