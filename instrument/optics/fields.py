"""Complex fields at the SLM plane: Laguerre–Gauss modes, the ±l petal target, the input beam,
and the overlap measures used to check a hologram.

Frame: beam frame x right, y up, origin on the beam axis, φ = atan2(y, x) counter-clockwise.
Lengths: any unit, the same for coordinates and waists (the hologram code uses µm or SLM px).

LG_p^l at its waist (SLM facts sheet Sec. 2), normalised to unit power:

    LG_p^l = √(2 p!/(π (p+|l|)!)) · (1/w0) · (√2 r/w0)^{|l|} · L_p^{|l|}(2r²/w0²) · e^{−r²/w0²} · e^{ilφ}

Petal target (facts Sec. 2; paper Sec. 2): U = (LG_0^{+l} + e^{iα} LG_0^{−l})/√2
= (2/(w0√(π|l|!))) (√2 r/w0)^{|l|} e^{−r²/w0²} · e^{iα/2} cos(lφ − α/2), so |U|² ∝ cos²(lφ − α/2)
with 2|l| petals at φ_k = (α/2 + kπ)/l — the convention of ``angvel.instrument.sim.beams.PetalBeam``
(its ``phase`` is α; the facts sheet calls it δ).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize, special

from angvel.instrument.checks import finite_float, integer, nonnegative_float, positive_float

from angvel.instrument.optics.errors import SlmParameterError


def check_l(l: object, name: str = "l") -> int:
    """Return the azimuthal index as a non-zero int; raise ParameterError naming the value."""
    value = integer(name, l)
    if value == 0:
        raise SlmParameterError(f"{name} must be a non-zero integer, got 0")
    return value


def lg_mode(p: int, l: int, w0: float, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """LG_p^l(x, y) at its waist, complex, unit power (∫|LG|² dx dy = 1 in the unit of x, y).

    p: radial index ≥ 0; l: azimuthal index (any integer, sign = handedness e^{ilφ});
    w0: waist, same unit as x, y. Raises ParameterError for p < 0, non-integer p or l, or w0 ≤ 0.
    """
    p = integer("p", p)
    l = integer("l", l)
    if p < 0:
        raise SlmParameterError(f"p must be >= 0, got {p}")
    w0 = positive_float("w0", w0)
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    al = abs(l)
    r2 = (x * x + y * y) / (w0 * w0)
    log_norm = 0.5 * (
        math.log(2.0) + special.gammaln(p + 1) - math.log(math.pi) - special.gammaln(p + al + 1)
    ) - math.log(w0)
    # (√2 r/w0)^{|l|} e^{ilφ} = (√2 (x ± iy)/w0)^{|l|}: no trigonometry needed
    helical = ((math.sqrt(2.0) / w0) * (x + 1j * math.copysign(1.0, l) * y)) ** al
    field = math.exp(log_norm) * helical * np.exp(-r2)
    if p > 0:
        field = field * special.eval_genlaguerre(p, al, 2.0 * r2)
    return field


def petal_field(l: int, w0: float, relative_phase: float, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The ±l, p = 0 petal target U = (LG_0^{+l} + e^{iα} LG_0^{−l})/√2, complex, unit power.

    l: non-zero integer; w0: waist (unit of x, y); relative_phase α: rad (rotates the petals by
    α/(2l)). Raises SlmParameterError for l = 0, non-integer l or w0 ≤ 0.
    """
    l = check_l(l)
    alpha = finite_float("relative_phase", relative_phase)
    return (lg_mode(0, l, w0, x, y) + np.exp(1j * alpha) * lg_mode(0, -l, w0, x, y)) / math.sqrt(2.0)


@dataclass(frozen=True)
class InputBeam:
    """The laser beam that illuminates the SLM: real amplitude E_in(x, y), centred on the panel.

    waist_um: w_in, 1/e² intensity radius of the Gaussian, µm (the geometric mean of the two
    axes if elliptical). Imperfections (an input beam that is not quite Gaussian; the paper,
    Sec. 3.2, measured a 7 % area deviation from a Gaussian fit, see
    :func:`gaussian_area_deviation`):
    ellipticity: ε = w_y/w_x with w_x·w_y = w_in² (1 = round);
    halo_fraction: η, fraction of the power in a broader, round, coaxial Gaussian halo of
    waist ``halo_waist_ratio``·w_in.
    Intensity: |E_in|² = (1 − η)·G(x, y; w_x, w_y) + η·G(x, y; w_h, w_h),
    G = (2/(π w_x w_y)) exp(−2x²/w_x² − 2y²/w_y²), W/µm² per W.
    Raises ParameterError for w_in ≤ 0, ε ≤ 0, η outside [0, 1) or a halo ratio ≤ 0.
    """

    waist_um: float
    ellipticity: float = 1.0
    halo_fraction: float = 0.0
    halo_waist_ratio: float = 3.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "waist_um", positive_float("input_beam.waist_um", self.waist_um))
        object.__setattr__(
            self, "ellipticity", positive_float("input_beam.ellipticity", self.ellipticity)
        )
        eta = nonnegative_float("input_beam.halo_fraction", self.halo_fraction)
        if eta >= 1.0:
            raise SlmParameterError(f"input_beam.halo_fraction must be < 1, got {eta!r}")
        object.__setattr__(self, "halo_fraction", eta)
        object.__setattr__(
            self, "halo_waist_ratio", positive_float("input_beam.halo_waist_ratio", self.halo_waist_ratio)
        )

    @property
    def is_gaussian(self) -> bool:
        """True if the beam is a pure round Gaussian (no halo, no ellipticity)."""
        return self.halo_fraction == 0.0 and self.ellipticity == 1.0

    def intensity(self, x_um: np.ndarray, y_um: np.ndarray) -> np.ndarray:
        """|E_in|², W/µm² per W of beam power, at beam-frame points (µm)."""
        x = np.asarray(x_um, dtype=np.float64)
        y = np.asarray(y_um, dtype=np.float64)

        def gauss(wx: float, wy: float) -> np.ndarray:
            return (2.0 / (math.pi * wx * wy)) * np.exp(-2.0 * (x * x / (wx * wx) + y * y / (wy * wy)))

        w = self.waist_um
        root_e = math.sqrt(self.ellipticity)
        out = (1.0 - self.halo_fraction) * gauss(w / root_e, w * root_e)
        if self.halo_fraction > 0.0:
            wh = w * self.halo_waist_ratio
            out = out + self.halo_fraction * gauss(wh, wh)
        return out

    def amplitude(self, x_um: np.ndarray, y_um: np.ndarray) -> np.ndarray:
        """E_in = √|E_in|² (real, flat phase: the curvature is assumed removed), √(W)/µm."""
        return np.sqrt(self.intensity(x_um, y_um))

    def describe(self) -> dict:
        """Parameters as a plain dict."""
        return {
            "waist_um": self.waist_um,
            "ellipticity": self.ellipticity,
            "halo_fraction": self.halo_fraction,
            "halo_waist_ratio": self.halo_waist_ratio,
        }


def inner_product(u: np.ndarray, e: np.ndarray) -> complex:
    """⟨u, e⟩ = Σ conj(u)·e over all samples (complex)."""
    return complex(np.sum(np.conj(u) * e))


def overlap_fidelity(target: np.ndarray, field: np.ndarray) -> float:
    """F = |⟨U, E⟩|² / (⟨U, U⟩⟨E, E⟩) of two complex fields sampled on the same points
    (SLM facts Sec. 5.4): 1 for fields equal up to a complex factor, 0 for orthogonal ones.

    Raises SlmParameterError for mismatched shapes or a zero field.
    """
    u = np.asarray(target, dtype=np.complex128)
    e = np.asarray(field, dtype=np.complex128)
    if u.shape != e.shape:
        raise SlmParameterError(f"fields must have the same shape, got {u.shape} and {e.shape}")
    nu = inner_product(u, u).real
    ne = inner_product(e, e).real
    if nu <= 0.0 or ne <= 0.0:
        raise SlmParameterError("overlap of a field that is zero everywhere")
    return abs(inner_product(u, e)) ** 2 / (nu * ne)


def mode_coefficients(
    field: np.ndarray, x: np.ndarray, y: np.ndarray, w0: float, l_values: list[int], p_max: int
) -> dict[tuple[int, int], complex]:
    """Projections c_{p,l} = ⟨LG_p^l, E⟩ / ‖E‖ of a field on LG modes of waist w0.

    field: complex samples at beam-frame points (x, y) on a regular grid of unit spacing in
    the unit of w0 (e.g. px); l_values: azimuthal indices; p_max: largest radial index.
    Σ|c|² ≤ 1; each |c|² is the power fraction of the field in that mode.
    """
    e = np.asarray(field, dtype=np.complex128)
    norm = math.sqrt(inner_product(e, e).real)
    if norm <= 0.0:
        raise SlmParameterError("mode projection of a field that is zero everywhere")
    p_top = integer("p_max", p_max)
    out: dict[tuple[int, int], complex] = {}
    for l in l_values:
        for p in range(p_top + 1):
            mode = lg_mode(p, l, w0, x, y)
            out[(p, l)] = inner_product(mode, e) / norm
    return out


def gaussian_area_deviation(intensity: np.ndarray, x: np.ndarray, y: np.ndarray) -> float:
    """The paper's beam-quality number (Sec. 3.2): fit a round Gaussian h·e^{−2ρ²/w²} (height h
    and width w free) to the intensity about its centroid, and return the relative difference
    of integrated areas (∫I − ∫I_fit)/∫I.

    intensity: non-negative samples on the grid of beam-frame coordinates x (cols), y (rows).
    Raises SlmParameterError for a zero or negative image.
    """
    img = np.asarray(intensity, dtype=np.float64)
    if img.min() < 0 or img.max() <= 0:
        raise SlmParameterError("intensity must be non-negative and not all zero")
    xx, yy = np.meshgrid(np.asarray(x, np.float64), np.asarray(y, np.float64))
    total = img.sum()
    cx = float((img * xx).sum() / total)
    cy = float((img * yy).sum() / total)
    rho2 = ((xx - cx) ** 2 + (yy - cy) ** 2).ravel()
    data = img.ravel() / img.max()
    w_guess = math.sqrt(2.0 * float((img.ravel() * rho2).sum() / total))

    def model(r2: np.ndarray, h: float, w: float) -> np.ndarray:
        return h * np.exp(-2.0 * r2 / (w * w))

    (h, w), _ = optimize.curve_fit(model, rho2, data, p0=(1.0, w_guess))
    fit_total = float(model(rho2, h, w).sum()) * img.max()
    return (total - fit_total) / total
