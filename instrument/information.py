"""The information limit of a burst: the Cramér–Rao bound on Ω.

How good could an Ω estimate from one burst be? For a burst of n samples
V_k = μ_k(θ) + n_k with Gaussian noise of variance v_k, the Fisher information of the
parameters θ is

    F_ij = Σ_k ∂_i μ_k ∂_j μ_k / v_k  +  ½ Σ_k ∂_i v_k ∂_j v_k / v_k²,

and no unbiased estimator of Ω has a smaller variance than the Ω element of F⁻¹, i.e. one
over the Schur complement F_ΩΩ − F_Ωn F_nn⁻¹ F_nΩ of the nuisance block. Every parameter
other than Ω is unknown per burst (:data:`ORBIT_PARAMETERS` and the chosen
:data:`NUISANCES`), so the information they share with Ω is lost.

**The signal model** (Eq. 1): μ(t) = G·a·P(x(t), y(t); r) + b with the particle centre on
its orbit, x = c_x + R cos(θ₀ + Ω t), y = c_y + R sin(θ₀ + Ω t), t = k/f_s from the first
sample on the grid (the simulator's timing). P is the particle-blurred intensity g * I
(px²) of the scene's beam; G the detector gain, a the amplitude (laser power ×
reflectivity × gain error: they enter only as a product, so one parameter stands for all),
b the offset (V), r the particle radius (px), s the waist factor (w₀ → s·w₀; P_s(x) =
s²·P_{r/s}(x/s), :mod:`~angvel.instrument.sim.fieldbank`). The orbit centre is taken in
Cartesian form (c_x, c_y) = D(cos φ, sin φ): the bound on Ω does not depend on how the
nuisances are parametrized, and the Cartesian form is regular at D = 0 where φ is not.

**Derivatives need a smooth signal**: the simulator samples the blurred field bilinearly,
whose gradient jumps at every pixel edge. Here P is the bicubic interpolating spline of the
same field (:class:`scipy.interpolate.RectBivariateSpline`, s = 0: it passes through the
simulator's pixel values, within 3·10⁻⁴ of the field's peak between them on the paper scene)
and ∂P/∂x, ∂P/∂y are the spline's analytic derivatives; ∂P/∂r is a central difference of
fields blurred with discs of radius r ± :data:`RADIUS_STEP` (the field is smooth in r).
The tests check every column of the Jacobian against finite differences of μ.

**The noise** is the scene's detector: v = σ² + (G a)² P / k_shot + LSB²/12 (white noise,
shot noise in its Gaussian limit, the ADC's quantization as uniform noise — valid while
the LSB is not much larger than σ). The detector's low-pass filter is left out: an
invertible linear filter changes neither the information nor the bound (the filtered
samples determine the unfiltered ones), apart from edge samples far from any burst.

**What the bound is and is not.** It is a *local* bound: the curvature of the likelihood at
the true parameters. It says nothing of the discrete ambiguities of paper Fig. 6 — orbits
far apart in (Ω, R, D, φ) that give nearly the same burst — which lie beyond it; nor of
R > R_c (Sec. 6.1), where the arc through the petals is nearly its tangent and R and Ω
trade against each other: there the bound grows large but stays finite, and a burst of such
an orbit is reported with ``bounded`` False and the reason when a critical radius is given.
A bound of zero (a noiseless detector) or infinity (Ω not locally identifiable: its column
lies in the span of the others) is reported with ``bounded`` False and the reason, never as
NaN.

:func:`scene_limit` gives a scene's limit as paper Fig. 5 does: the rms bound on σ_Ω/Ω per
bin of |Ω| (the bins of :mod:`~angvel.instrument.regress.evaluate`'s Fig. 5) over orbits drawn
from its training ranges, and their average over the bins centred at or below 800 rad/s.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import RectBivariateSpline

from angvel.instrument.errors import ParameterError, TrajectoryError
from angvel.instrument.sim.field import build_field
from angvel.instrument.sim.particle import Particle
from angvel.instrument.sim.scene import Scene
from angvel.instrument.sim.simulator import Simulator
from angvel.instrument.sim.trajectory import ArcTrajectory

#: The orbit and arrival parameters, always unknown: Ω (rad/s), θ₀ (rad, orbit angle at the
#: first sample — the arrival time), R (px), the orbit centre c_x, c_y (px).
ORBIT_PARAMETERS = ("omega", "theta0", "R", "centre_x", "centre_y")
#: The nuisances a bound may treat as unknown per burst: the amplitude a (dimensionless, × the
#: detector gain), the offset b (V), the particle radius r (px), the waist factor s.
NUISANCES = ("amplitude", "offset", "particle_radius", "waist")
#: The nuisances unknown per burst by default (the waist is a property of the run, calibrated
#: once; pass it to treat it as unknown per burst too).
DEFAULT_NUISANCES = ("amplitude", "offset", "particle_radius")
#: Half-step (px) of the central difference in the particle radius.
RADIUS_STEP = 0.25
#: A Schur complement below this fraction of F_ΩΩ (after scaling) means Ω is not locally
#: identifiable: the burst's change with Ω is a combination of its changes with the others.
IDENTIFIABLE = 1e-10
#: Samples whose noiseless collected power is below this fraction of the field's peak carry
#: no signal; a burst needs at least as many signal samples as unknowns.
SIGNAL_LEVEL = 1e-6
#: Fields (with their splines) a :class:`BurstModel` keeps, keyed by particle radius.
_KEPT_FIELDS = 12


@dataclass(frozen=True)
class BurstParameters:
    """The parameters of one burst's noiseless signal.

    omega: Ω, rad/s (signed, > 0 counter-clockwise); theta0: orbit angle at the first
    sample, rad; R: orbit radius, px; centre_x, centre_y: orbit centre, px (beam frame);
    amplitude: a (× the detector gain, nominal 1); offset: b, V; particle_radius: r, px;
    waist: s (w₀ → s·w₀, nominal 1); n_samples: samples at f_s from the first one.
    Raises ParameterError for a non-finite value, Ω = 0, R, r, s or a ≤ 0, or n_samples < 1.
    """

    omega: float
    theta0: float
    R: float
    centre_x: float
    centre_y: float
    n_samples: int
    amplitude: float = 1.0
    offset: float = 0.0
    particle_radius: float = 20.0
    waist: float = 1.0

    def __post_init__(self) -> None:
        for name in ("omega", "theta0", "R", "centre_x", "centre_y", "amplitude", "offset",
                     "particle_radius", "waist"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ParameterError(f"burst parameter {name} must be a finite number, got {v!r}")
        if self.omega == 0:
            raise ParameterError("burst parameter omega must be non-zero (rad/s), got 0")
        for name in ("R", "amplitude", "particle_radius", "waist"):
            if getattr(self, name) <= 0:
                raise ParameterError(f"burst parameter {name} must be > 0, got {getattr(self, name)!r}")
        if not (isinstance(self.n_samples, (int, np.integer)) and self.n_samples >= 1):
            raise ParameterError(f"burst parameter n_samples must be an integer >= 1, got {self.n_samples!r}")

    def vector(self, names: tuple[str, ...]) -> np.ndarray:
        """The values of the parameters ``names`` (in that order), float64."""
        return np.array([float(getattr(self, n)) for n in names])

    def with_vector(self, names: tuple[str, ...], values: np.ndarray) -> "BurstParameters":
        """A copy with the parameters ``names`` set to ``values``."""
        from dataclasses import replace

        return replace(self, **{n: float(v) for n, v in zip(names, values)})


@dataclass(frozen=True, eq=False)
class _SmoothField:
    spline: RectBivariateSpline
    peak: float


class BurstModel:
    """The smooth noiseless signal μ(t) of a scene's bursts and its Jacobian (module docstring).

    scene: the beam, particle kernel, grid, f_s and detector (gain, offset, noise) used.
    Fields for each particle radius asked for are built on first use and kept (a few).
    """

    def __init__(self, scene: Scene) -> None:
        if not isinstance(scene, Scene):
            raise ParameterError(f"scene must be a Scene, got {type(scene).__name__}")
        self.scene = scene
        x, y = scene.grid.pixel_centres()
        self._x = x
        self._y_up = y[::-1].copy()  # the spline wants increasing coordinates: rows bottom-up
        self._fields: OrderedDict[float, _SmoothField] = OrderedDict()
        self._timing = Simulator(scene)  # the simulator's sample count of a pass (it builds no field)

    def _field(self, radius: float) -> _SmoothField:
        key = round(float(radius), 9)
        found = self._fields.get(key)
        if found is not None:
            self._fields.move_to_end(key)
            return found
        s = self.scene
        blurred = build_field(s.beam, Particle(radius=key, kernel=s.particle.kernel), s.grid)
        spline = RectBivariateSpline(self._y_up, self._x, blurred.values[::-1], kx=3, ky=3, s=0)
        made = _SmoothField(spline, blurred.peak)
        self._fields[key] = made
        if len(self._fields) > _KEPT_FIELDS:
            self._fields.popitem(last=False)
        return made

    def field_peak(self, radius: float | None = None) -> float:
        """Largest blurred-field value on the grid for particle radius ``radius`` (px; the
        scene's when None), px²."""
        return self._field(self.scene.particle.radius if radius is None else radius).peak

    def power(self, x: np.ndarray, y: np.ndarray, radius: float, waist: float = 1.0) -> np.ndarray:
        """Collected power P (px²) at beam-frame points (x, y) (px) from the smooth field, for a
        particle of radius ``radius`` (px) in a beam of waist factor ``waist``."""
        f = self._field(radius / waist)
        return waist * waist * f.spline.ev(np.asarray(y) / waist, np.asarray(x) / waist)

    def times(self, n_samples: int) -> np.ndarray:
        """Sample times t_k = k / f_s, s, k = 0 … n − 1."""
        return np.arange(int(n_samples), dtype=np.float64) / self.scene.fs

    def mean(self, p: BurstParameters) -> np.ndarray:
        """μ_k (V): the noiseless detector output of the burst ``p`` (no filter, no ADC)."""
        return self.mean_and_jacobian(p, ())[0]

    def mean_and_jacobian(
        self, p: BurstParameters, names: tuple[str, ...] = ORBIT_PARAMETERS + DEFAULT_NUISANCES
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """μ (n,), V; its Jacobian J (n, len(names)) with respect to the parameters ``names``
        (units: V per unit of each parameter); and P (n,), the collected power, px².

        Raises ParameterError for a name not in :data:`ORBIT_PARAMETERS` + :data:`NUISANCES`.
        """
        unknown = [n for n in names if n not in ORBIT_PARAMETERS + NUISANCES]
        if unknown:
            raise ParameterError(f"unknown burst parameter(s) {unknown}: choose from {ORBIT_PARAMETERS + NUISANCES}")
        det = self.scene.detector
        t = self.times(p.n_samples)
        theta = p.theta0 + p.omega * t
        c, s_ = np.cos(theta), np.sin(theta)
        x = p.centre_x + p.R * c
        y = p.centre_y + p.R * s_
        sw = p.waist
        f = self._field(p.particle_radius / sw)
        u, v = x / sw, y / sw
        F = f.spline.ev(v, u)
        P = sw * sw * F
        # ∂P/∂x = s²·∂F/∂u·(1/s) = s·F_u; the spline's first argument is y (rows), second x
        Px = sw * f.spline.ev(v, u, dy=1)
        Py = sw * f.spline.ev(v, u, dx=1)
        scale = det.gain * p.amplitude
        mu = scale * P + det.offset + p.offset
        cols = []
        for n in names:
            if n == "omega":
                d = (-Px * s_ + Py * c) * p.R * t
            elif n == "theta0":
                d = (-Px * s_ + Py * c) * p.R
            elif n == "R":
                d = Px * c + Py * s_
            elif n == "centre_x":
                d = Px
            elif n == "centre_y":
                d = Py
            elif n == "amplitude":
                d = P / p.amplitude
                cols.append(scale * d)
                continue
            elif n == "offset":
                cols.append(np.ones_like(P))
                continue
            elif n == "particle_radius":
                d = sw * sw * self._dF_dr(p.particle_radius / sw, u, v) / sw
            else:  # waist: P = s²·F_{r/s}(x/s) → ∂P/∂s = 2sF − r·∂F/∂ρ − s·(u F_u + v F_v)
                dF_dr = self._dF_dr(p.particle_radius / sw, u, v)
                Fu, Fv = Px / sw, Py / sw
                d = 2 * sw * F - p.particle_radius * dF_dr - sw * (u * Fu + v * Fv)
            cols.append(scale * d)
        J = np.column_stack(cols) if cols else np.empty((P.size, 0))
        return mu, J, P

    def _dF_dr(self, r: float, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        h = RADIUS_STEP
        hi = self._field(r + h).spline.ev(v, u)
        lo = self._field(r - h).spline.ev(v, u)
        return (hi - lo) / (2 * h)

    def variance(self, p: BurstParameters, P: np.ndarray, noise_std: float | None = None) -> np.ndarray:
        """Noise variance v_k (V²) of each sample with collected power P (px²): σ² + (G a)² P /
        k_shot + LSB²/12 (module docstring); σ = ``noise_std`` (V), the scene's when None."""
        det = self.scene.detector
        sigma = det.noise_std if noise_std is None else float(noise_std)
        var = np.full(P.shape, sigma**2)
        if det.shot_counts_per_unit is not None:
            var = var + (det.gain * p.amplitude) ** 2 * np.maximum(P, 0.0) / det.shot_counts_per_unit
        if det.adc_bits is not None:
            lo, hi = det.adc_range  # type: ignore[misc]
            lsb = (hi - lo) / (2**det.adc_bits - 1)
            var = var + lsb * lsb / 12.0
        return var

    def parameters_of(self, trajectory: ArcTrajectory, particle_radius: float | None = None,
                      amplitude: float = 1.0, offset: float = 0.0, waist: float = 1.0) -> BurstParameters:
        """The burst parameters of an arc transit as the simulator samples it: θ₀ at the
        grid entry, as many samples as it takes. Raises TrajectoryError if it never crosses
        the grid."""
        gp = trajectory.grid_pass(self.scene.grid)
        if gp is None:
            raise TrajectoryError(f"trajectory {trajectory.describe()} never crosses the grid")
        cx, cy = trajectory.centre
        return BurstParameters(
            omega=trajectory.omega, theta0=gp.start, R=trajectory.R, centre_x=cx, centre_y=cy,
            n_samples=self._timing.sample_count(gp), amplitude=amplitude, offset=offset,
            particle_radius=self.scene.particle.radius if particle_radius is None else particle_radius,
            waist=waist,
        )


@dataclass(frozen=True)
class BurstBound:
    """The Cramér–Rao bound on Ω of one burst.

    omega: the true Ω, rad/s; omega_std: the bound √[F⁻¹]_ΩΩ, rad/s (0 for a noiseless
    detector, inf when Ω is not locally identifiable); relative: omega_std / |Ω|;
    bounded: True when the bound is finite, positive and below |Ω| — otherwise ``reason``
    says why (noiseless detector, not identifiable, too few signal samples, a bound not
    below |Ω|, R > R_c);
    parameters: the unknowns, Ω first; information_kept: the fraction of Ω's Fisher
    information left once the other unknowns are estimated (Schur complement / F_ΩΩ);
    n_samples: samples of the pass; signal_samples: those with collected power above
    :data:`SIGNAL_LEVEL` of the field's peak; snr: peak |μ − baseline| / √(min v).
    """

    omega: float
    omega_std: float
    relative: float
    bounded: bool
    reason: str
    parameters: tuple[str, ...]
    information_kept: float
    n_samples: int
    signal_samples: int
    snr: float

    def to_json(self) -> dict:
        """The bound as a JSON-ready dict (inf written as None, with ``reason``)."""
        def num(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None

        return {"omega": self.omega, "omega_std": num(self.omega_std), "relative": num(self.relative),
                "bounded": self.bounded, "reason": self.reason, "parameters": list(self.parameters),
                "information_kept": self.information_kept, "n_samples": self.n_samples,
                "signal_samples": self.signal_samples, "snr": num(self.snr)}


def fisher_information(J: np.ndarray, var: np.ndarray, dvar: np.ndarray | None = None) -> np.ndarray:
    """F = Jᵀ diag(1/v) J (+ ½ ∂vᵀ diag(1/v²) ∂v when the variance depends on the parameters):
    the Fisher information of Gaussian samples with mean Jacobian J (n, p), variances v (n,) and
    variance Jacobian ∂v (n, p). Raises ParameterError for a non-positive variance."""
    if not np.all(var > 0):
        raise ParameterError(f"noise variances must be > 0, got min {float(np.min(var))!r}")
    W = J / var[:, None]
    F = J.T @ W
    if dvar is not None:
        Wv = dvar / var[:, None]
        F = F + 0.5 * (Wv.T @ Wv)
    return 0.5 * (F + F.T)


def omega_bound_from_fisher(F: np.ndarray) -> tuple[float, float]:
    """(√[F⁻¹]₀₀, information kept) for Fisher matrix F whose first parameter is Ω.

    The nuisance block is scaled to unit diagonal and pseudo-inverted over its eigenvalues above
    1e-12 of the largest (a parameter the burst does not depend on carries no information and
    takes none from Ω). Returns (inf, 0) when the Schur complement is below
    :data:`IDENTIFIABLE` × F_ΩΩ.
    """
    f00 = float(F[0, 0])
    if not f00 > 0:
        return math.inf, 0.0
    if F.shape[0] == 1:
        return 1.0 / math.sqrt(f00), 1.0
    b = F[1:, 0]
    N = F[1:, 1:]
    d = np.sqrt(np.clip(np.diag(N), 0.0, None))
    live = d > 0
    bs = b[live] / d[live]
    Ns = N[np.ix_(live, live)] / np.outer(d[live], d[live])
    w, V = np.linalg.eigh(Ns)
    keep = w > 1e-12 * max(float(w.max()), 0.0) if w.size else np.zeros(0, bool)
    proj = V[:, keep].T @ bs
    taken = float(np.sum(proj * proj / w[keep]))
    schur = f00 - taken
    kept = schur / f00
    if not kept > IDENTIFIABLE:
        return math.inf, max(kept, 0.0)
    return 1.0 / math.sqrt(schur), kept


class InformationLimit:
    """Cramér–Rao bounds on Ω for a scene's bursts (module docstring).

    scene: the scene; nuisances: the parameters besides the orbit unknown per burst (a subset of
    :data:`NUISANCES`); critical_radius: R_c, px — bursts of orbits with R above it are reported
    ``bounded`` False (Sec. 6.1); None does not check.
    Raises ParameterError for an unknown nuisance or a non-positive critical radius.
    """

    def __init__(self, scene: Scene, nuisances: tuple[str, ...] = DEFAULT_NUISANCES,
                 critical_radius: float | None = None) -> None:
        bad = [n for n in nuisances if n not in NUISANCES]
        if bad:
            raise ParameterError(f"unknown nuisance(s) {bad}: choose from {NUISANCES}")
        if critical_radius is not None and not (math.isfinite(critical_radius) and critical_radius > 0):
            raise ParameterError(f"critical_radius must be > 0 px, got {critical_radius!r}")
        self.model = BurstModel(scene)
        self.scene = scene
        self.parameters = ORBIT_PARAMETERS + tuple(nuisances)
        self.critical_radius = critical_radius

    def bound(self, p: BurstParameters, noise_std: float | None = None) -> BurstBound:
        """The bound on Ω of the burst ``p`` with detector noise σ = ``noise_std`` (V; the
        scene's when None). Raises ParameterError for a negative or non-finite noise_std."""
        if noise_std is not None and not (math.isfinite(noise_std) and noise_std >= 0):
            raise ParameterError(f"noise_std must be >= 0 V, got {noise_std!r}")
        mu, J, P = self.model.mean_and_jacobian(p, self.parameters)
        peak = self.model.field_peak(p.particle_radius / p.waist) * p.waist**2
        return self.bound_of_signal(p, mu, J, P, peak, noise_std)

    def bound_of_signal(self, p: BurstParameters, mu: np.ndarray, J: np.ndarray, P: np.ndarray,
                        field_peak: float, noise_std: float | None = None) -> BurstBound:
        """The bound from a burst's mean μ (V), Jacobian J (columns: :attr:`parameters`) and
        collected power P (px²) — for signals this class's model does not make itself (a probe
        whose pattern changes within the burst); field_peak: the peak collected power (px²) that
        :data:`SIGNAL_LEVEL` is a fraction of; noise_std: σ, V (the scene's when None)."""
        var = self.model.variance(p, P, noise_std)
        level = SIGNAL_LEVEL * field_peak
        n_signal = int(np.count_nonzero(P > level))
        baseline = self.scene.detector.offset + p.offset
        peak = float(np.max(np.abs(mu - baseline))) if mu.size else 0.0
        om = float(p.omega)

        def result(std: float, bounded: bool, reason: str, kept: float, snr: float) -> BurstBound:
            rel = std / abs(om) if math.isfinite(std) else math.inf
            return BurstBound(om, std, rel, bounded, reason, self.parameters, kept, p.n_samples, n_signal, snr)

        if not np.any(var > 0):
            return result(0.0, False, "noiseless detector: the burst holds unlimited information (the bound is 0)",
                          1.0, math.inf)
        snr = peak / math.sqrt(float(var.min()))
        k = len(self.parameters)
        if n_signal < k:
            return result(math.inf, False, f"too few samples: {n_signal} carry signal, fewer than the {k} unknowns",
                          0.0, snr)
        dvar = None
        det = self.scene.detector
        if det.shot_counts_per_unit is not None:
            dvar = (det.gain * p.amplitude) * J / det.shot_counts_per_unit
            if "amplitude" in self.parameters:  # v depends on a² and P: ∂v/∂a = 2 G² a P / k
                i = self.parameters.index("amplitude")
                dvar[:, i] = 2 * det.gain**2 * p.amplitude * np.maximum(P, 0.0) / det.shot_counts_per_unit
            if "offset" in self.parameters:
                dvar[:, self.parameters.index("offset")] = 0.0
        F = fisher_information(J, var, dvar)
        std, kept = omega_bound_from_fisher(F)
        if not math.isfinite(std):
            return result(std, False, "Ω is not locally identifiable: the burst's change with Ω is a combination of "
                                      "its changes with the other unknowns", kept, snr)
        if std >= abs(om):
            return result(std, False, f"Ω barely changes the burst: the bound {std:.3g} rad/s is not below |Ω|",
                          kept, snr)
        if self.critical_radius is not None and p.R > self.critical_radius:
            return result(std, False, f"R = {p.R:.0f} px > R_c = {self.critical_radius:.0f} px: the arc is nearly its "
                                      "tangent and R trades against Ω (Sec. 6.1)", kept, snr)
        return result(std, True, "", kept, snr)

    def bound_of(self, trajectory: ArcTrajectory, particle_radius: float | None = None,
                 noise_std: float | None = None) -> BurstBound:
        """The bound on Ω of the simulator's transit of ``trajectory`` (its own timing), for a
        particle of ``particle_radius`` (px; the scene's when None) and a detector noise σ of
        ``noise_std`` (V; the scene's when None). Raises TrajectoryError if it never crosses the grid."""
        p = self.model.parameters_of(trajectory, particle_radius=particle_radius)
        return self.bound(p, noise_std)


@dataclass(frozen=True)
class SceneLimit:
    """A scene's information limit as paper Fig. 5 reads it.

    bins: one dict per Fig. 5 bin of |Ω| (``lo``, ``hi``, ``centre``, ``count`` of bounded
    bursts, ``rms_relative``: √mean (σ_CRB/Ω)², ``median_relative``) — a bin with no bounded
    burst has ``reason`` instead; average_relative_50_800: the mean of ``rms_relative`` over
    bins centred at or below 800 rad/s (None with ``average_reason`` when there is none);
    unbounded: count of bursts per reason they have no bound; bounds: every burst's bound;
    nuisances: the unknowns besides the orbit; median_relative_50_800: the median σ_CRB/|Ω| of the
    bounded bursts with 50 ≤ |Ω| ≤ 800 rad/s (the rms is dominated by the few bursts whose bound
    is large; the median says what a typical burst holds).
    """

    bins: list
    average_relative_50_800: float | None
    average_reason: str | None
    unbounded: dict
    bounds: list = field(repr=False)
    nuisances: tuple[str, ...] = ()
    median_relative_50_800: float | None = None

    def to_json(self) -> dict:
        """The limit as a JSON-ready dict (without the per-burst bounds)."""
        return {"bins": self.bins, "average_relative_50_800": self.average_relative_50_800,
                "average_reason": self.average_reason, "median_relative_50_800": self.median_relative_50_800,
                "unbounded": self.unbounded,
                "n_bursts": len(self.bounds), "nuisances": list(self.nuisances),
                "note": "local Cramér–Rao bound: the discrete ambiguities of paper Fig. 6 lie beyond it"}


def bin_bounds(bounds: list[BurstBound], nuisances: tuple[str, ...] = (), scale: float = 1.0) -> SceneLimit:
    """Bin per-burst bounds by |Ω| into the Fig. 5 bins (module docstring); ``scale``: the
    bins' factor for a scene at another f_s than 100 kHz
    (:func:`angvel.instrument.regress.evaluate.fig5_scale`)."""
    from angvel.instrument.regress.evaluate import BIN_LOW, BIN_WIDTH, N_BINS

    om = np.array([abs(b.omega) for b in bounds])
    rel = np.array([b.relative for b in bounds])
    ok = np.array([b.bounded for b in bounds], dtype=bool)
    unbounded: dict[str, int] = {}
    for b in bounds:
        if not b.bounded:
            key = b.reason.split(":")[0]
            unbounded[key] = unbounded.get(key, 0) + 1
    bins = []
    edges = (BIN_LOW + BIN_WIDTH * np.arange(N_BINS + 1)) * scale
    top = 800.0 * scale
    for a, c in zip(edges[:-1], edges[1:]):
        sel = ok & (om >= a) & (om < c)
        n = int(sel.sum())
        entry: dict = {"lo": float(a), "hi": float(c), "centre": float(0.5 * (a + c)), "count": n}
        if n:
            entry["rms_relative"] = float(np.sqrt(np.mean(rel[sel] ** 2)))
            entry["median_relative"] = float(np.median(rel[sel]))
        else:
            entry["reason"] = "no bounded burst in this bin"
        bins.append(entry)
    in_range = [b["rms_relative"] for b in bins if "rms_relative" in b and b["centre"] <= top]
    avg = float(np.mean(in_range)) if in_range else None
    why = None if in_range else f"no bin centred at or below {top:g} rad/s holds a bounded burst"
    mid = ok & (om >= BIN_LOW * scale) & (om <= top)
    median = float(np.median(rel[mid])) if mid.any() else None
    return SceneLimit(bins, avg, why, unbounded, list(bounds), tuple(nuisances), median)


def scene_limit(scene: Scene, n_transits: int, rng: np.random.Generator,
                nuisances: tuple[str, ...] = DEFAULT_NUISANCES,
                critical_radius: float | None = None) -> SceneLimit:
    """The scene's information limit over ``n_transits`` orbits drawn from its training ranges
    with ``rng`` (a few hundred suffice for the Fig. 5 average), at the scene's nominal particle
    and detector. Raises ParameterError for n_transits < 1 or an rng that is not a Generator."""
    from angvel.instrument.sim.sampler import sample_orbits

    if not isinstance(rng, np.random.Generator):
        raise ParameterError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if not (isinstance(n_transits, (int, np.integer)) and n_transits >= 1):
        raise ParameterError(f"n_transits must be an integer >= 1, got {n_transits!r}")
    limit = InformationLimit(scene, nuisances, critical_radius)
    orbits = sample_orbits(scene, int(n_transits), rng)
    bounds = []
    for tr in orbits.trajectories():
        try:
            bounds.append(limit.bound_of(tr))
        except TrajectoryError:
            continue  # an orbit that never reaches the grid makes no burst
    return bin_bounds(bounds, tuple(nuisances))
