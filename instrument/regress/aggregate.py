"""A flow's Ω from many per-burst estimates: the mean, its interval, and whether one Ω fits.

A steady flow gives many bursts; each unflagged estimate Ω̂ᵢ ± σᵢ (rad/s) is one particle's
angular velocity. :class:`FlowAggregate` keeps, in fixed memory, what the flow's Ω needs:

- the plain mean Ω̄ = Σ Ω̂ᵢ / n with its Student-t interval (the statistics of the estimates);
- the σ-weighted mean Σ wᵢ Ω̂ᵢ / Σ wᵢ, wᵢ = 1/σᵢ², beside it. The two differ because σ_Ω grows
  with Ω̂ (σ/Ω is roughly constant, paper Fig. 5): the estimates that came out low get the
  larger weights, so the weighted mean lies below the plain one by about (σ/Ω)² × Ω̄. The
  plain mean is the one the interval is built on;
- a χ² consistency check of the estimates against one Ω, χ² = Σ wᵢ (Ω̂ᵢ − Ω̄_w)² on n − 1
  degrees of freedom: a steady flow and a model whose σ_Ω holds give χ²/(n − 1) near 1 (below 1
  when σ_Ω is conservative); a p-value below :data:`CHI2_P_WARN` says the estimates scatter more
  than their σ_Ω allow — the flow is not steady (turbulence, a gradient across the probe) or
  the model's σ_Ω is too small for this experiment;
- the number of estimates that would give a chosen precision.

The model's response: over the held-out transits of its card (the Fig. 5 evaluation, unflagged
estimates binned by true |Ω|), the mean estimate is E[Ω̂ | Ω], which differs from Ω (a model
may read a few per cent high). :class:`ResponseCalibration` fits a smooth curve through those bin
means (a cubic in Ω, weighted by each bin's standard error, over the bins below the limit of
linearity) and inverts it: the flow's Ω is the Ω whose expected estimate is the mean of the
estimates. Its systematic uncertainty u_sys (relative) combines the fitted curve's own
uncertainty there, how much the model's bias moves between the scenes of its envelope (half
the range of the unflagged bias over the card's standard-panel rows inside its envelope), and
how much it moves with the orbit geometry (D, φ) over the held-out set (a flow's particles all
orbit one axis, so their mean carries that geometry's bias, not the prior's average).

When the experiment states where the axis is — D₀ ± δD px, φ₀ ± δφ rad, half-widths of what
it knows (scene ``[flow]``: ``axis_D``, ``axis_phi``, ``axis_D_tolerance``,
``axis_phi_tolerance``) — and that lies inside the geometry the card's held-out set covers, the
geometry term is not the spread but :class:`GeometryResponse`: the mean is divided by
(1 + b(D₀, φ₀)) / (1 + b̄), b the card's quadratic fit of the relative error over (D, φ) and b̄ its
mean over the held-out set (to which the response curve belongs), and the geometry's
uncertainty is that of the fit at (D₀, φ₀), its lack of fit, and the gradient of b across the
tolerance (a uniform half-width: |∂b/∂D| δD/√3, likewise for φ). A burst measures the
particle's speed at the probe, so Ω scales with the distance to the axis the model assumed:
how well the experiment knows D sets the floor of the flow's interval.

When the run simulated the flow it states (:mod:`angvel.instrument.regress.flowcal`), that
simulation is the calibration instead of the card's curve and geometry fit: the flow's Ω is the
one whose simulated mean estimate is the run's, dΩ/dΩ̂ the inverse response there, and u_sys
combines the simulation's own uncertainty with the model's scene spread (the experiment lies in
the envelope, not necessarily at the declared scene) — no geometry term, since the simulated
transits are the stated flow's.

The 95 % interval of the flow's Ω is the calibrated mean ± √(h² + (1.96 u_sys Ω)²), h the Student-t
half-width carried through the inverse curve — so that it holds the truth and not only the
mean of the estimates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy import stats

from angvel.instrument.errors import ParameterError

if TYPE_CHECKING:
    from angvel.instrument.regress.flowcal import FlowCalibration

#: Confidence level of the flow's interval.
CONFIDENCE = 0.95
#: Below this χ² p-value the estimates are called inconsistent with one Ω.
CHI2_P_WARN = 1e-3
#: Bins of the card's evaluation with fewer unflagged estimates are not used for the response.
MIN_BIN_COUNT = 10
#: Degree of the response polynomial E[Ω̂ | Ω].
RESPONSE_DEGREE = 3


@dataclass(frozen=True)
class AxisGeometry:
    """Where the experiment says the rotation axis is: D (px) and φ (rad) from the beam axis,
    each ± a tolerance (the half-width of what it knows, ≥ 0; 0: exactly there, as on the
    virtual bench). Raises ParameterError for a non-finite value or a negative tolerance."""

    D: float
    phi: float
    D_tolerance: float = 0.0
    phi_tolerance: float = 0.0

    def __post_init__(self) -> None:
        for name in ("D", "phi", "D_tolerance", "phi_tolerance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ParameterError(f"axis geometry {name} must be a finite number, got {v!r}")
        if self.D_tolerance < 0 or self.phi_tolerance < 0:
            raise ParameterError(f"axis tolerances must be >= 0, got D ± {self.D_tolerance!r} px, "
                                 f"φ ± {self.phi_tolerance!r} rad")


@dataclass(frozen=True)
class GeometryResponse:
    """The card's quadratic b(D, φ) of the relative error Ω̂/Ω − 1 (``metrics.trusted.geometry.fit``,
    :func:`angvel.instrument.regress.evaluate.geometry_fit`): centre (px, rad), scale (px, rad),
    coefficients of 1, x, y, x², xy, y² and their covariance, mean_rel_error b̄, the D and φ
    ranges it was fitted over, and its lack of fit (relative)."""

    centre: tuple[float, float]
    scale: tuple[float, float]
    coefficients: np.ndarray
    covariance: np.ndarray
    mean_rel_error: float
    D_range: tuple[float, float]
    phi_range: tuple[float, float]
    lack_of_fit: float

    @classmethod
    def from_card(cls, card: dict) -> GeometryResponse | None:
        """The fit in a model card, or None when the card has none (an older card)."""
        fit = ((((card.get("metrics") or {}).get("trusted") or {}).get("geometry") or {}).get("fit"))
        if not fit:
            return None
        return cls(tuple(fit["centre"]), tuple(fit["scale"]), np.asarray(fit["coefficients"], dtype=np.float64),
                   np.asarray(fit["covariance"], dtype=np.float64), float(fit["mean_rel_error"]),
                   tuple(fit["D_range"]), tuple(fit["phi_range"]), float(fit["lack_of_fit_rel"]))

    def covers(self, g: AxisGeometry) -> bool:
        """True when the whole tolerance box of ``g`` lies inside the fitted D and φ ranges."""
        return (self.D_range[0] <= g.D - g.D_tolerance and g.D + g.D_tolerance <= self.D_range[1]
                and self.phi_range[0] <= g.phi - g.phi_tolerance and g.phi + g.phi_tolerance <= self.phi_range[1])

    def _row(self, D: float, phi: float) -> np.ndarray:
        x = (D - self.centre[0]) / self.scale[0]
        y = (phi - self.centre[1]) / self.scale[1]
        return np.array([1.0, x, y, x * x, x * y, y * y])

    def bias(self, D: float, phi: float) -> float:
        """b(D, φ), relative."""
        return float(self._row(D, phi) @ self.coefficients)

    def correction(self, g: AxisGeometry) -> tuple[float, float]:
        """(factor, u_geo) at ``g``: the mean estimate is divided by ``factor`` = (1 + b)/(1 + b̄);
        u_geo (relative) combines the fit's own uncertainty there, its lack of fit and the
        gradient of b across the tolerance box (uniform half-widths)."""
        row = self._row(g.D, g.phi)
        b = float(row @ self.coefficients)
        var = max(float(row @ self.covariance @ row), 0.0) + self.lack_of_fit ** 2
        var += self._tolerance_var(g)
        return (1.0 + b) / (1.0 + self.mean_rel_error), math.sqrt(var) / (1.0 + b)

    def _tolerance_var(self, g: AxisGeometry) -> float:
        row = self._row(g.D, g.phi)
        c = self.coefficients
        x, y = row[1], row[2]
        db_dD = (c[1] + 2 * c[3] * x + c[4] * y) / self.scale[0]
        db_dphi = (c[2] + c[4] * x + 2 * c[5] * y) / self.scale[1]
        return (db_dD * g.D_tolerance) ** 2 / 3.0 + (db_dphi * g.phi_tolerance) ** 2 / 3.0

    def tolerance_term(self, g: AxisGeometry) -> float:
        """The relative uncertainty of the bias from where in its tolerance box the axis lies:
        the gradient of b across it, uniform half-widths (|∂b/∂D| δD/√3 ⊕ |∂b/∂φ| δφ/√3)."""
        return math.sqrt(self._tolerance_var(g)) / (1.0 + self.bias(g.D, g.phi))


@dataclass(frozen=True)
class ResponseCalibration:
    """E[Ω̂ | Ω] of a model's unflagged estimates and its uncertainty (module docstring).

    coefficients: the fitted polynomial in Ω (rad/s, highest power first, as numpy.polyfit);
    covariance: their covariance; omega_range: (lo, hi) rad/s, the bin centres it was fitted
    over (outside it there is no correction); scene_spread: relative, half the range of the
    model's unflagged bias over the scenes of its envelope (0 when the card has no panel);
    source: what it was made from; geometry_spread: relative, the rms of the mean error over
    cells of orbit geometry (D, φ) of the held-out set (the card's ``metrics.trusted.geometry``;
    0 when the card has none) — a flow sits at one geometry.
    """

    coefficients: np.ndarray
    covariance: np.ndarray
    omega_range: tuple[float, float]
    scene_spread: float
    source: str
    geometry_spread: float = 0.0
    geometry: GeometryResponse | None = None

    @classmethod
    def from_card(cls, card: dict) -> ResponseCalibration | None:
        """The calibration of a model card's held-out evaluation (``metrics.trusted.bins``,
        else ``metrics.bins``) and standard panel; None when the card has fewer than
        ``RESPONSE_DEGREE + 2`` usable bins (then no correction is made and no systematic
        uncertainty is known)."""
        metrics = card.get("metrics") or {}
        bins = (metrics.get("trusted") or {}).get("bins") or metrics.get("bins") or []
        limit = metrics.get("limit_of_linearity_rad_s")
        rows = [b for b in bins if b.get("count", 0) >= MIN_BIN_COUNT and b.get("mean") is not None
                and b.get("std") is not None and (limit is None or b["centre"] <= limit)]
        if len(rows) < RESPONSE_DEGREE + 2:
            return None
        x = np.array([b["centre"] for b in rows], dtype=np.float64)
        y = np.array([b["mean"] for b in rows], dtype=np.float64)
        sem = np.array([max(b["std"], 1e-9) / math.sqrt(b["count"]) for b in rows], dtype=np.float64)
        coef, cov = np.polyfit(x, y, RESPONSE_DEGREE, w=1.0 / sem, cov=True)
        biases = [r["unflagged"]["bias"] for r in (card.get("panels") or {}).get("standard", [])
                  if r.get("inside_envelope") and (r.get("unflagged") or {}).get("bias") is not None]
        spread = 0.5 * (max(biases) - min(biases)) if len(biases) >= 2 else 0.0
        geometry = ((metrics.get("trusted") or {}).get("geometry") or {}).get("spread_rel")
        held = metrics.get("heldout") or {}
        source = (f"{len(rows)} bins of {held.get('n_bursts', metrics.get('n_transits', '?'))} held-out transits"
                  + (f", bias spread over {len(biases)} panel scenes" if len(biases) >= 2 else ", no panel")
                  + (", geometry spread" if geometry is not None else ", no geometry spread in the card"))
        return cls(coef, cov, (float(x[0]), float(x[-1])), float(spread), source,
                   float(geometry) if geometry is not None else 0.0, GeometryResponse.from_card(card))

    def expected(self, omega: float) -> float:
        """E[Ω̂ | Ω], rad/s."""
        return float(np.polyval(self.coefficients, omega))

    def _slope(self, omega: float) -> float:
        return float(np.polyval(np.polyder(self.coefficients), omega))

    def geometry_term(self, geometry: AxisGeometry | None) -> tuple[float, float, str]:
        """(factor, u_geo, how) for the flow's axis: with a stated ``geometry`` the card's fit
        covers, its correction (:meth:`GeometryResponse.correction`); otherwise factor 1 and the
        spread over the held-out geometries. ``how`` says which, for the summary."""
        fit = self.geometry
        if geometry is not None and fit is not None and fit.covers(geometry):
            factor, u = fit.correction(geometry)
            return factor, u, (f"geometry D = {geometry.D:g} ± {geometry.D_tolerance:g} px, φ = {geometry.phi:.4g} ± "
                               f"{geometry.phi_tolerance:.3g} rad: bias {100 * (factor - 1):+.2f} % corrected, "
                               f"± {100 * u:.2f} %")
        if geometry is not None and fit is not None:
            why = (f"the stated axis (D = {geometry.D:g} ± {geometry.D_tolerance:g} px, φ = {geometry.phi:.4g} ± "
                   f"{geometry.phi_tolerance:.3g} rad) is not inside the model's held-out geometry "
                   f"(D {fit.D_range[0]:.0f}–{fit.D_range[1]:.0f} px, φ {fit.phi_range[0]:.3f}–{fit.phi_range[1]:.3f} rad)")
        elif geometry is not None:
            why = "the model card has no geometry fit"
        else:
            why = "no axis geometry stated"
        return 1.0, self.geometry_spread, f"{why}: the spread over the held-out geometries, ± {100 * self.geometry_spread:.2f} %"

    def invert(self, mean_estimate: float, geometry: AxisGeometry | None = None) -> tuple[float, float, float] | None:
        """(Ω, dΩ/dΩ̂, u_sys) for a mean estimate (rad/s): the Ω whose expected estimate it is
        (at the stated axis ``geometry``, :meth:`geometry_term`), the inverse's slope dΩ/dΩ̂
        there, and the relative systematic uncertainty; None when no Ω of the fitted range gives
        that estimate or the curve is not increasing there."""
        factor, u_geo, _ = self.geometry_term(geometry)
        return self.invert_with(mean_estimate, factor, u_geo)

    def invert_with(self, mean_estimate: float, factor: float, u_geo: float) -> tuple[float, float, float] | None:
        """:meth:`invert` with a geometry term already known (``factor``, ``u_geo`` of
        :meth:`geometry_term`)."""
        inv = self._invert(mean_estimate / factor)
        if inv is None:
            return None
        omega, slope_inv, u_curve = inv
        return omega, slope_inv / factor, math.hypot(u_curve, self.scene_spread, u_geo)

    def _invert(self, mean_estimate: float) -> tuple[float, float, float] | None:
        lo, hi = self.omega_range
        grid = np.linspace(lo, hi, 2001)
        resp = np.polyval(self.coefficients, grid)
        if not (resp[0] <= mean_estimate <= resp[-1]) or np.any(np.diff(resp) <= 0):
            return None
        omega = float(np.interp(mean_estimate, resp, grid))
        for _ in range(3):  # polish on the polynomial itself
            omega -= (self.expected(omega) - mean_estimate) / self._slope(omega)
        slope = self._slope(omega)
        if not slope > 0:
            return None
        powers = omega ** np.arange(RESPONSE_DEGREE, -1, -1, dtype=np.float64)
        u_curve = math.sqrt(max(float(powers @ self.covariance @ powers), 0.0)) / slope / omega
        return omega, 1.0 / slope, u_curve


@dataclass(frozen=True)
class FlowOmega:
    """The flow's Ω from n unflagged estimates (module docstring). rad/s unless said.

    n; mean (plain), std (of the estimates); t_low, t_high: the plain mean's Student-t interval
    (None for n < 2); weighted_mean and weighted_sem (1/√Σw; None without finite σ);
    omega: the flow's Ω — the calibrated mean, or the plain mean when ``calibrated`` is False;
    low, high: its interval at ``confidence`` (None for n < 2); half_width_rel: (high − low) /
    2 / omega; systematic_rel: u_sys (None without a calibration); calibration_note: why there
    is no calibration, if there is none; chi2, dof, chi2_p: the consistency check (None for
    n < 2 or without finite σ); consistent: chi2_p ≥ :data:`CHI2_P_WARN` (None when unknown);
    geometry_note: which geometry term the systematic uncertainty holds, and its size
    (:meth:`ResponseCalibration.geometry_term`; None without a calibration) — or, calibrated by
    simulating the stated flow, what was simulated; simulation: that calibration
    (:meth:`~angvel.instrument.regress.flowcal.FlowCalibration.to_json`; None: the card's);
    skipped: estimates the aggregate refused (not finite: an estimate carried to the probe by
    the flow's law without a usable orbit radius, :func:`~angvel.instrument.regress.flowcal.carried_to_probe`).
    """

    n: int
    mean: float
    std: float
    t_low: float | None
    t_high: float | None
    weighted_mean: float | None
    weighted_sem: float | None
    omega: float
    low: float | None
    high: float | None
    calibrated: bool
    systematic_rel: float | None
    calibration_note: str | None
    chi2: float | None
    dof: int
    chi2_p: float | None
    confidence: float = CONFIDENCE
    geometry_note: str | None = None
    simulation: dict | None = None
    skipped: int = 0

    @property
    def half_width_rel(self) -> float | None:
        """Half the interval over Ω (None without an interval)."""
        if self.low is None or self.high is None or self.omega == 0:
            return None
        return 0.5 * (self.high - self.low) / abs(self.omega)

    @property
    def consistent(self) -> bool | None:
        """True when the estimates are consistent with one Ω (χ² p ≥ CHI2_P_WARN)."""
        return None if self.chi2_p is None else self.chi2_p >= CHI2_P_WARN

    def n_for_precision(self, relative: float) -> int | None:
        """Estimates needed for a statistical ± ``relative`` (e.g. 0.01) 95 % half-width of the
        mean, from the scatter seen so far (normal approximation; None for n < 2 or a zero
        mean). The systematic part does not shrink with n: see :meth:`reachable`."""
        if not relative > 0:
            raise ParameterError(f"precision must be a fraction > 0, got {relative!r}")
        if self.n < 2 or self.mean == 0:
            return None
        z = float(stats.norm.ppf(0.5 + self.confidence / 2))
        return max(2, math.ceil((z * self.std / (relative * abs(self.mean))) ** 2))

    def reachable(self, relative: float) -> bool:
        """False when the systematic uncertainty alone is wider than ± ``relative``."""
        return self.systematic_rel is None or 1.96 * self.systematic_rel < relative

    def to_json(self) -> dict:
        """A JSON-ready dict (None where a value does not exist; never NaN)."""

        def num(v: float | None) -> float | None:
            return float(v) if v is not None and math.isfinite(v) else None

        return {
            "n_estimates": self.n, "omega_mean": num(self.mean), "omega_std": num(self.std),
            "omega_ci95": [num(self.low), num(self.high)] if self.low is not None else None,
            "omega": num(self.omega), "calibrated": self.calibrated,
            "half_width_rel": num(self.half_width_rel), "systematic_rel": num(self.systematic_rel),
            "calibration_note": self.calibration_note, "geometry_note": self.geometry_note,
            "calibrated_by": (None if not self.calibrated else "simulation" if self.simulation else "card"),
            "simulation": self.simulation,
            "student_t_ci95": [num(self.t_low), num(self.t_high)] if self.t_low is not None else None,
            "weighted_mean": num(self.weighted_mean), "weighted_sem": num(self.weighted_sem),
            "chi2": num(self.chi2), "dof": self.dof, "chi2_p": num(self.chi2_p), "consistent": self.consistent,
            "n_for_1pct": self.n_for_precision(0.01), "reachable_1pct": self.reachable(0.01),
            "skipped_estimates": self.skipped,
        }


def _tolerance(calibration: ResponseCalibration | None, geometry: AxisGeometry | None) -> tuple[float, str]:
    """The part of a simulated calibration's uncertainty from the axis tolerances (the
    simulation puts the axis at its stated place): the card's geometry gradient across the
    tolerance box, or, without a fit that covers it, the card's whole geometry spread; 0 for
    an exact axis."""
    if geometry is None or (geometry.D_tolerance == 0 and geometry.phi_tolerance == 0):
        return 0.0, ""
    fit = calibration.geometry if calibration is not None else None
    if fit is not None and fit.covers(geometry):
        u = fit.tolerance_term(geometry)
        return u, f"; the axis tolerance (D ± {geometry.D_tolerance:g} px, φ ± {geometry.phi_tolerance:.3g} rad) ± {100 * u:.2f} %"
    u = calibration.geometry_spread if calibration is not None else 0.0
    return u, (f"; the axis tolerance is outside the card's geometry fit: its whole geometry spread ± {100 * u:.2f} %"
               if calibration is not None else "; the axis tolerance is not accounted for (no model card)")


class FlowAggregate:
    """Running sums of unflagged estimates (Ω̂, σ) for :class:`FlowOmega`, in fixed memory.

    Add estimates with :meth:`add` (rad/s; non-finite Ω̂ are refused, counted in ``skipped``);
    :meth:`result` gives the flow's Ω with ``calibration`` (or the plain mean without one).
    """

    def __init__(self) -> None:
        self.n = 0
        self.skipped = 0
        self._mean = 0.0
        self._m2 = 0.0
        self._n_w = 0
        self._sw = 0.0
        self._swx = 0.0
        self._swxx = 0.0

    @property
    def mean(self) -> float | None:
        """The plain mean of the estimates so far, rad/s (None with none)."""
        return self._mean if self.n else None

    def add(self, omega: float, sigma: float | None) -> None:
        """One unflagged estimate Ω̂ ± σ (rad/s; σ None or not finite: kept out of the
        weighted mean and χ²)."""
        x = float(omega)
        if not math.isfinite(x):
            self.skipped += 1
            return
        self.n += 1
        d = x - self._mean
        self._mean += d / self.n
        self._m2 += d * (x - self._mean)
        if sigma is not None and math.isfinite(sigma) and sigma > 0:
            w = 1.0 / (sigma * sigma)
            self._n_w += 1
            self._sw += w
            self._swx += w * x
            self._swxx += w * x * x

    def extend(self, omega: np.ndarray, sigma: np.ndarray | None = None) -> None:
        """Add many estimates at once (arrays, rad/s; as :meth:`add` for each, vectorized: the
        moments are merged with Chan's pairwise update)."""
        x = np.asarray(omega, dtype=np.float64).ravel()
        s = None if sigma is None else np.asarray(sigma, dtype=np.float64).ravel()
        if s is not None and s.shape != x.shape:
            raise ParameterError(f"omega and sigma must have the same length, got {x.size} and {s.size}")
        ok = np.isfinite(x)
        self.skipped += int(x.size - ok.sum())
        if s is not None:
            s = s[ok]
        x = x[ok]
        m = int(x.size)
        if m == 0:
            return
        mean_b = float(x.mean())
        m2_b = float(((x - mean_b) ** 2).sum())
        n = self.n + m
        d = mean_b - self._mean
        self._m2 += m2_b + d * d * self.n * m / n
        self._mean += d * m / n
        self.n = n
        if s is not None:
            good = np.isfinite(s) & (s > 0)
            w = 1.0 / s[good] ** 2
            xg = x[good]
            self._n_w += int(good.sum())
            self._sw += float(w.sum())
            self._swx += float((w * xg).sum())
            self._swxx += float((w * xg * xg).sum())

    def result(self, calibration: ResponseCalibration | None, why_none: str | None = None,
               confidence: float = CONFIDENCE, geometry: AxisGeometry | None = None,
               simulated: FlowCalibration | None = None) -> FlowOmega | None:
        """The flow's Ω (module docstring), or None with no estimate. ``why_none`` is the note
        kept when ``calibration`` is None; ``geometry``: the flow's axis as the experiment
        states it (:meth:`ResponseCalibration.geometry_term`); ``simulated``: the stated flow's
        simulated calibration of this aggregate's mean (it replaces the card's curve; the
        card's scene spread is still added)."""
        n = self.n
        if n == 0:
            return None
        mean = self._mean
        std = math.sqrt(self._m2 / (n - 1)) if n > 1 else 0.0
        t_half = float(stats.t.ppf(0.5 + confidence / 2, n - 1)) * std / math.sqrt(n) if n > 1 else None
        wmean = wsem = chi2 = p = None
        dof = self._n_w - 1
        if self._n_w >= 1:
            wmean = self._swx / self._sw
            wsem = 1.0 / math.sqrt(self._sw)
        if self._n_w >= 2:
            chi2 = max(self._swxx - self._swx ** 2 / self._sw, 0.0)
            p = float(stats.chi2.sf(chi2, dof))
        omega, low, high, sys_rel, note, calibrated = mean, None, None, None, why_none, False
        inv = geometry_note = None
        if simulated is not None:
            if not math.isclose(simulated.mean_estimate, mean, rel_tol=1e-9):
                raise ParameterError(f"the simulated calibration inverts a mean of {simulated.mean_estimate!r} rad/s, "
                                     f"not this aggregate's {mean!r}")
            spread = calibration.scene_spread if calibration is not None else 0.0
            u_tol, tol_note = _tolerance(calibration, geometry)
            inv = (simulated.omega, simulated.slope, math.hypot(simulated.u_sim, spread, u_tol))
            geometry_note = (simulated.note + (f"; the model's bias spread over its envelope ± {100 * spread:.2f} %"
                                               if calibration is not None else "") + tol_note)
        elif calibration is not None:
            factor, u_geo, geometry_note = calibration.geometry_term(geometry)
            inv = calibration.invert_with(mean, factor, u_geo)
        if simulated is None and calibration is not None and inv is None:
            note = (f"the mean estimate {mean:.1f} rad/s lies outside the model's calibrated response "
                    f"({calibration.omega_range[0]:g}–{calibration.omega_range[1]:g} rad/s): not corrected")
        if inv is not None:
            omega, dinv, sys_rel = inv
            calibrated, note = True, None
            if t_half is not None:
                z = float(stats.norm.ppf(0.5 + confidence / 2))
                half = math.hypot(t_half * dinv, z * sys_rel * omega)
                low, high = omega - half, omega + half
        elif t_half is not None:
            low, high = mean - t_half, mean + t_half
        return FlowOmega(
            n=n, mean=mean, std=std, t_low=None if t_half is None else mean - t_half,
            t_high=None if t_half is None else mean + t_half, weighted_mean=wmean, weighted_sem=wsem,
            omega=omega, low=low, high=high, calibrated=calibrated, systematic_rel=sys_rel,
            calibration_note=note, chi2=chi2, dof=max(dof, 0), chi2_p=p, confidence=confidence,
            geometry_note=geometry_note, simulation=simulated.to_json() if simulated is not None else None,
            skipped=self.skipped,
        )
