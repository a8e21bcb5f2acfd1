"""The sequential multi-Gaussian parameterization of a burst (paper Sec. 4.1.2, Eq. 3).

    y(t) = h + Σ_{n=1..K} A_n exp[−(t − μ_n)² / σ_n²],   K ≤ 2|l|

(Eq. 3 as printed lacks the minus sign in the exponent; a decaying Gaussian is meant.)

The scheme follows the paper: the offset starts at the noise level; Gaussians are seeded at
the peaks of a smoothed copy with amplitudes from the peak heights and widths 1/10 of the
rect-effective width; fits are weighted by the smoothed copy; while the residual exceeds
110 % of the noise level a Gaussian is added at the largest residual (it may be negative)
and the burst is refitted; at most 2|l| Gaussians; a fit is accepted if r² > 0.9 (Sec. 6.2).

Numerics: the burst is rescaled internally (baseline removed, peak = 1), so the normalized
result does not depend on the signal's units; float64 throughout. The amplitudes and offset
enter linearly and are eliminated by variable projection (Golub–Pereyra, with Kaufman's
Jacobian), so scipy's least_squares only searches the 2K centres and widths, with an
analytic Jacobian. "Residual exceeds the noise level" is read as: the residual RMS exceeds
``residual_factor`` × the noise σ (with a floor, ``model_floor`` of the peak, below which
a sum of Gaussians is taken to be exact — a noise-free burst would otherwise never stop).
Reaching 2|l| Gaussians without meeting that is not itself a rejection; the r² test decides.

Feature schema v3 asks for ``fixed_k=True``: always 2|l| Gaussians, so that K (and with it
the slots) does not follow the noise level (docs/signal.md, "Fitter").

Determinism: the unbounded fits go through MINPACK's Levenberg–Marquardt (scipy's leastsq) on
a problem padded with one extra parameter and residual (:data:`MINPACK_PAD`), because SciPy's
C translation of MINPACK (1.15 on; seen in 1.17.1) reads one element past the end of its
Jacobian buffer when ``qrfac`` recomputes the norm of the last column (``enorm(m-j, …)`` where
MINPACK's Fortran takes m−j−1 elements), so the fit of ~1 burst in 1000 depended on what
happened to lie in the heap. The pad makes that element an exact zero and leaves every other
operation of the fit as it was (docs/signal.md, "Fitter").
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage, optimize
from scipy import signal as sps
from scipy.linalg import lapack

from angvel.instrument.signal.presets import FitPreset

REASON_TOO_FEW = "too few points"
REASON_NONFINITE = "non-finite samples"
REASON_NO_SIGNAL = "no signal above the noise floor"
REASON_NO_CONVERGENCE = "no convergence"
REASON_R2 = "r² too low"
REASON_R2_MAXG = "r² too low with 2|l| Gaussians (needs more)"

R2_MIN = 0.9

#: The pad of the Levenberg–Marquardt problem: its one Jacobian entry (dimensionless, as the
#: weighted, normalized residuals). The pad parameter p enters one extra residual MINPACK_PAD·p
#: and nothing else, so J_pad = [[J, 0], [0, MINPACK_PAD]] stays block-diagonal through MINPACK's
#: Householder QR; its gradient and step are exactly 0, so p stays at its start, 0. Below the
#: norm of any column of a real fit that is not exactly 0 (so column pivoting takes it last; a
#: column of an exactly vanishing Gaussian is never renormed) and still a normal float64 (MINPACK
#: never squares it unscaled: enorm scales small values, the rest are ratios).
MINPACK_PAD = 1e-300


@dataclass(frozen=True)
class GaussianFit:
    """The result of parameterizing one burst.

    accepted / reason: whether the fit passed, and why not. n_gaussians: K of the final
    fit; n_gaussians_first: K of the first fit. Physical parameters, sorted by centre:
    amplitude A_n (V), centre μ_n (s after the burst's first sample), width σ_n (s, as in
    Eq. 3), offset h (V). r2: coefficient of determination; max_error: max |residual| / the
    burst's peak above the baseline; rect_time: rect-effective width (s); duration: time
    between 10 % and 90 % of the cumulative area (s); peak_snr: smoothed peak above the
    baseline / noise σ; converged_to_noise: the residual reached the noise level; nfev:
    function evaluations over all fits; seconds: wall time of the fit; baseline: the noise
    level the fit was given (V), the baseline of the schema-v3 core (features.burst_core).
    """

    accepted: bool
    reason: str
    n_gaussians: int = 0
    n_gaussians_first: int = 0
    amplitude: np.ndarray = field(default_factory=lambda: np.empty(0))
    centre: np.ndarray = field(default_factory=lambda: np.empty(0))
    width: np.ndarray = field(default_factory=lambda: np.empty(0))
    offset: float = 0.0
    r2: float = 0.0
    max_error: float = 0.0
    rect_time: float = 0.0
    duration: float = 0.0
    peak_snr: float = 0.0
    converged_to_noise: bool = False
    nfev: int = 0
    seconds: float = 0.0
    baseline: float = 0.0

    def model(self, t: np.ndarray) -> np.ndarray:
        """Eq. 3 evaluated at times ``t`` (s after the burst's first sample), V."""
        t = np.asarray(t, dtype=np.float64)
        out = np.full_like(t, self.offset)
        for a, m, s in zip(self.amplitude, self.centre, self.width):
            out += a * np.exp(-(((t - m) / s) ** 2))
        return out


def _rejected(reason: str, t0: float, **kw) -> GaussianFit:
    return GaussianFit(accepted=False, reason=reason, seconds=time.perf_counter() - t0, **kw)


class _VarPro:
    """Variable projection for a sum of K Gaussians plus an offset, weighted by w.

    The nonlinear parameters are θ = (μ_1..μ_K, ln σ_1..ln σ_K), so widths stay positive
    without bounds and MINPACK's Levenberg–Marquardt can be used.
    """

    def __init__(self, u: np.ndarray, y: np.ndarray, sqrt_w: np.ndarray) -> None:
        self.u = u
        self.y = y
        self.sw = sqrt_w
        self.swy = sqrt_w * y
        self._key: bytes | None = None
        self._jac_key: bytes | None = None
        self._r_pad: np.ndarray | None = None
        self._jac_pad: np.ndarray | None = None

    def _solve(self, theta: np.ndarray) -> None:
        key = theta.tobytes()
        if key == self._key:
            return
        k = theta.size // 2
        mu, sg = theta[:k], np.exp(np.minimum(np.maximum(theta[k:], -30.0), 30.0))
        z = (self.u[:, None] - mu) / sg
        with np.errstate(over="ignore", under="ignore"):
            phi = np.exp(-z * z)  # far tails underflow to 0, as they should
        wb = np.empty((self.u.size, k + 1))
        wb[:, :k] = self.sw[:, None] * phi
        wb[:, k] = self.sw
        gram = wb.T @ wb
        # A little ridge (1e-6 of the trace) keeps coinciding Gaussians solvable and stops
        # pairs of huge cancelling amplitudes; it biases real amplitudes by ~1e-6.
        gram.flat[:: k + 2] += 1e-6 * gram.trace() + 1e-300
        # LAPACK's Cholesky (potrf/potrs) called directly: what linalg.cho_factor/cho_solve
        # call, to the bit, without their per-call checks (half the time of a small fit).
        cho, info = lapack.dpotrf(gram, lower=0, clean=0)
        if info == 0:
            self._cho = cho
            c = self._cho_solve(wb.T @ self.swy)
        else:  # not positive definite (info > 0; < 0 cannot happen for a square float64)
            self._cho = None
            c = np.linalg.lstsq(wb, self.swy, rcond=None)[0]
        self._key = key
        self.z, self.phi, self.c, self.wb, self.sg = z, phi, c, wb, sg
        self.r = wb @ c - self.swy

    def _cho_solve(self, b: np.ndarray) -> np.ndarray:
        x, info = lapack.dpotrs(self._cho, b, lower=0)
        if info != 0:
            raise ValueError(f"LAPACK potrs: illegal value in argument {-info}")
        return x

    def residual_padded(self, theta_pad: np.ndarray) -> np.ndarray:
        """The residual of the padded problem (θ, p): r(θ) and MINPACK_PAD·p (see MINPACK_PAD).

        For MINPACK only: the array is this problem's buffer, overwritten by the next call
        (leastsq copies what it gets at once; a minimizer that keeps its residuals needs
        :meth:`residual`)."""
        self._solve(theta_pad[:-1])
        out = self._r_pad
        if out is None or out.size != self.r.size + 1:
            out = self._r_pad = np.empty(self.r.size + 1)
        out[:-1] = self.r
        out[-1] = MINPACK_PAD * theta_pad[-1]
        return out

    def jacobian_padded(self, theta_pad: np.ndarray) -> np.ndarray:
        """The Jacobian of the padded problem: [[J(θ), 0], [0, MINPACK_PAD]] (a buffer, as
        :meth:`residual_padded`'s; its pad row and column are set once per shape)."""
        theta = theta_pad[:-1]
        key = theta.tobytes()
        out = self._jac_pad
        if key == self._jac_key and out is not None:  # leastsq asks for J(x0) twice
            return out
        jac = self.jacobian(theta)
        shape = (jac.shape[0] + 1, jac.shape[1] + 1)
        if out is None or out.shape != shape:
            out = self._jac_pad = np.zeros(shape)
            out[-1, -1] = MINPACK_PAD
        out[:-1, :-1] = jac
        self._jac_key = key
        return out

    def residual(self, theta: np.ndarray) -> np.ndarray:
        self._solve(theta)
        return self.r

    def jacobian(self, theta: np.ndarray) -> np.ndarray:
        self._solve(theta)
        k = theta.size // 2
        sg = self.sg
        ck = self.c[:k]
        # ∂φ/∂μ = φ·2z/σ, ∂φ/∂lnσ = φ·2z² (z = (u − μ)/σ); Kaufman: J = P⊥ W (∂Φ/∂θ) c.
        wphi2z = self.sw[:, None] * self.phi * (2.0 * self.z) * ck
        D = np.concatenate([wphi2z / sg, wphi2z * self.z], axis=1)
        wb = self.wb
        if self._cho is not None:
            proj = wb @ self._cho_solve(wb.T @ D)
        else:
            proj = wb @ np.linalg.lstsq(wb, D, rcond=None)[0]
        return D - proj

    def model(self) -> np.ndarray:
        """The fitted curve (unweighted) at the current θ."""
        return self.c[-1] + self.phi @ self.c[:-1]


@dataclass
class _FitOutcome:
    x: np.ndarray
    nfev: int
    ok: bool


def _least_squares(problem: _VarPro, x0: np.ndarray, preset: FitPreset, n: int) -> _FitOutcome:
    """One fit of the current Gaussians: unbounded Levenberg–Marquardt (MINPACK through
    scipy's leastsq, which has the least overhead per call), or trust-region reflective inside
    a box (centres within the burst ± 25 %, widths 0.3 point … 2n)."""
    if not preset.bounded:
        # On the padded problem (MINPACK_PAD): the same fit, without the read past the
        # Jacobian that made ~1 fit in 1000 depend on the heap.
        # full_output for MINPACK's nfev and for no warnings (without it leastsq warns when
        # maxfev is reached, the usual end of a `fast` fit)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # leastsq's cov_x, unused
            x, _, info, _, ier = optimize.leastsq(
                problem.residual_padded, np.append(x0, 0.0), Dfun=problem.jacobian_padded,
                full_output=True, ftol=preset.tol, xtol=preset.tol, gtol=0.0, maxfev=preset.max_nfev,
            )
        return _FitOutcome(np.array(x[:-1], dtype=np.float64), int(info["nfev"]), ier in (1, 2, 3, 4, 5))
    k = x0.size // 2
    lower = np.concatenate([np.full(k, -0.25 * n), np.full(k, math.log(0.3))])
    upper = np.concatenate([np.full(k, 1.25 * n), np.full(k, math.log(2.0 * n))])
    x0 = np.clip(x0, lower + 1e-9, upper - 1e-9)
    res = optimize.least_squares(
        problem.residual, x0, jac=problem.jacobian, bounds=(lower, upper), method="trf",
        x_scale="jac", ftol=preset.tol, xtol=preset.tol, gtol=preset.tol, max_nfev=preset.max_nfev,
    )
    return _FitOutcome(res.x, int(res.nfev), res.status >= 0)


def _block_average(y: np.ndarray, m: int) -> np.ndarray:
    n = (y.size // m) * m
    head = y[:n].reshape(-1, m).mean(axis=1)
    if n < y.size:
        head = np.append(head, y[n:].mean())
    return head


def fit_burst(
    samples: np.ndarray,
    fs: float,
    noise_level: float,
    noise_sigma: float,
    max_gaussians: int,
    preset: FitPreset,
    *,
    fixed_k: bool = False,
) -> GaussianFit:
    """Parameterize one burst with up to ``max_gaussians`` (= 2|l|) Gaussians (Eq. 3).

    samples: the burst with its tails (V, any float dtype); fs: Hz; noise_level: the
    baseline (V) the detector tracked; noise_sigma: the noise σ (V), may be 0. Never raises
    on bad data: a burst that cannot be parameterized is returned with accepted=False and a
    reason.

    fixed_k=False (feature schemas v1, v2): the paper's rule — Gaussians are added while the
    residual RMS exceeds ``preset.residual_factor`` × the noise σ, and seed peaks need a
    prominence of 3 σ of the smoothed copy, so K follows the noise level.
    fixed_k=True (schema v3): K = ``max_gaussians`` whatever the noise — seed peaks need only
    ``preset.seed_prominence`` of the smoothed peak, and Gaussians are added at the largest
    residuals until all 2|l| slots are used, so the fit's choices do not depend on σ. Fewer
    only when the burst does not hold 2|l| distinct Gaussians: when the added ones keep
    degenerating (more than 3 drops), the last fit whose Gaussians were all sound is kept
    instead of rejecting the burst.
    """
    t0 = time.perf_counter()
    y_raw = np.asarray(samples, dtype=np.float64).ravel()
    min_points = 3 * max_gaussians + 1
    if y_raw.size < min_points:
        return _rejected(f"{REASON_TOO_FEW} ({y_raw.size} < {min_points})", t0)
    if not np.all(np.isfinite(y_raw)) or not (math.isfinite(noise_level) and math.isfinite(noise_sigma)):
        return _rejected(REASON_NONFINITE, t0)
    scale = float(y_raw.max()) - noise_level
    if not scale > 0.0 or not math.isfinite(scale):
        return _rejected(REASON_NO_SIGNAL, t0)
    m = max(1, math.ceil(y_raw.size / preset.max_points))
    y = _block_average((y_raw - noise_level) / scale, m) if m > 1 else (y_raw - noise_level) / scale
    n = y.size
    sigma_n = max(noise_sigma, 0.0) / scale / math.sqrt(m)
    u = np.arange(n, dtype=np.float64)
    w_s = max(3, 2 * (n // 80) + 1)
    ys = ndimage.uniform_filter1d(y, w_s, mode="nearest")
    smooth_peak = float(ys.max())
    if not smooth_peak > 0.0:
        return _rejected(REASON_NO_SIGNAL, t0)
    tau_rect = float(y.sum()) / smooth_peak  # rect-effective width, points
    tau_rect = min(max(tau_rect, 1.0), float(n))
    width0 = max(tau_rect / 10.0, 0.5)
    if fixed_k:
        prominence = preset.seed_prominence * smooth_peak
    else:
        prominence = max(3.0 * sigma_n / math.sqrt(w_s), preset.seed_prominence * smooth_peak)
    peaks, props = sps.find_peaks(ys, prominence=prominence)
    if peaks.size == 0:
        peaks = np.array([int(np.argmax(ys))])
    elif peaks.size > max_gaussians:
        peaks = np.sort(peaks[np.argsort(props["prominences"])[::-1][:max_gaussians]])
    seeds_mu = [float(p) for p in peaks]
    k_first = len(seeds_mu)

    weights = np.clip(ys / smooth_peak, 0.0, None) + 0.05
    problem = _VarPro(u, y, np.sqrt(weights))
    tol = max(preset.residual_factor * sigma_n, preset.model_floor)
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    if ss_tot <= 0.0:
        return _rejected(REASON_NO_SIGNAL, t0)

    mu = list(seeds_mu)
    log_sg = [math.log(width0)] * len(mu)
    added: list[float] = []
    nfev = 0
    drops = 0
    last_good: tuple[np.ndarray, np.ndarray] | None = None
    warm = preset.warm_start
    converged = False
    while True:
        k = len(mu)
        try:
            res = _least_squares(problem, np.array(mu + log_sg, dtype=np.float64), preset, n)
        except (np.linalg.LinAlgError, ValueError) as exc:
            return _rejected(f"{REASON_NO_CONVERGENCE} ({type(exc).__name__})", t0, nfev=nfev)
        nfev += res.nfev
        if not res.ok or not np.all(np.isfinite(res.x)):
            return _rejected(REASON_NO_CONVERGENCE, t0, nfev=nfev)
        theta = res.x
        problem._solve(theta)
        width = np.exp(np.clip(theta[k:], -30.0, 30.0))
        # Degenerate Gaussians carry no information about the burst: one that wandered off
        # it, one wider than twice the burst (with a fixed K: than the burst; it only mimics
        # the offset), one narrower than a
        # third of a point, or one of a cancelling pair with an amplitude far above the peak.
        outside = (
            (theta[:k] < -0.25 * n)
            | (theta[:k] > 1.25 * n)
            | (width > (1.0 if fixed_k else 2.0) * n)
            | (width < 0.3)
            | (np.abs(problem.c[:k]) > 5.0)
        )
        if outside.any():
            drops += 1
            if drops > 3 or outside.all():
                if fixed_k and last_good is not None:
                    # The burst does not hold 2|l| distinct Gaussians (a transit over one or
                    # two petals): keep the last fit whose Gaussians were all sound.
                    theta, resid = last_good
                    problem._solve(theta)
                    break
                return _rejected(f"{REASON_NO_CONVERGENCE} (degenerate Gaussians)", t0, nfev=nfev)
            mu = list(theta[:k][~outside])
            log_sg = list(theta[k:][~outside])
            warm = True  # the seeds may hold the dropped Gaussian: go on from this fit
            continue
        problem._solve(theta)
        resid = y - problem.model()
        last_good = (theta, resid)
        rms = float(np.sqrt(np.mean(resid * resid)))
        if rms <= tol:
            converged = True
            if not fixed_k:
                break
        if k >= max_gaussians:
            break
        # New Gaussians at the largest residuals (the paper adds one per round; faster
        # presets add a few, at residual peaks at least two seed widths apart).
        new_mu: list[float] = []
        abs_r = np.abs(resid)
        order_r = np.argsort(abs_r)[::-1]
        # the candidates, largest first: residuals at least half the largest
        candidates = order_r[abs_r[order_r] >= 0.5 * abs_r[order_r[0]]].tolist()
        for idx in candidates:
            if len(new_mu) >= min(preset.gaussians_per_round, max_gaussians - k):
                break
            if all(abs(idx - q) >= 2 * width0 for q in new_mu):
                new_mu.append(float(idx))
        added += new_mu
        if warm:
            mu = list(theta[:k]) + new_mu
            log_sg = list(theta[k:]) + [math.log(width0)] * len(new_mu)
        else:  # the paper: restart from the peak seeds plus every residual Gaussian so far
            mu = seeds_mu + added
            log_sg = [math.log(width0)] * len(mu)

    c = problem.c
    if not np.all(np.isfinite(c)):
        return _rejected(REASON_NO_CONVERGENCE, t0, nfev=nfev)
    k = theta.size // 2
    r2 = 1.0 - float(np.sum(resid * resid)) / ss_tot
    max_err = float(np.max(np.abs(resid)))
    # Back to physical units: points → samples → s, normalized → V.
    order = np.argsort(theta[:k])
    centre_s = (m * theta[:k][order] + (m - 1) / 2.0) / fs
    width_s = m * np.exp(np.clip(theta[k:][order], -30.0, 30.0)) / fs  # as in _VarPro
    amp_v = c[:k][order] * scale
    offset_v = noise_level + c[k] * scale
    cum = np.cumsum(np.clip(y, 0.0, None))
    if cum[-1] > 0:
        t10, t90 = np.interp([0.1 * cum[-1], 0.9 * cum[-1]], cum, u)
        duration = (t90 - t10) * m / fs
    else:
        duration = 0.0
    sigma_floor = 1e-5 * scale
    peak_snr = smooth_peak * scale / max(noise_sigma, sigma_floor)
    common = dict(
        n_gaussians=k, n_gaussians_first=k_first, amplitude=amp_v, centre=centre_s, width=width_s,
        offset=offset_v, r2=r2, max_error=max_err, rect_time=tau_rect * m / fs, duration=duration,
        peak_snr=peak_snr, converged_to_noise=converged, nfev=nfev, baseline=noise_level,
    )
    if r2 <= R2_MIN:
        reason = REASON_R2_MAXG if (k >= max_gaussians and not converged) else REASON_R2
        return GaussianFit(accepted=False, reason=reason, seconds=time.perf_counter() - t0, **common)
    return GaussianFit(accepted=True, reason="", seconds=time.perf_counter() - t0, **common)
