"""Flows as data: how the particles that cross the probe orbit one rotation axis.

A flow kind says how the particles' angular velocity Ω about the rotation axis depends on
their orbit radius R (paper, Appendix: solid-body rotation Ω = const, whose vorticity is 2Ω;
free vortex Ω = α R⁻², whose vorticity is zero; the sensor measures each particle's Ω about its
orbit centre and cannot tell the two apart from one burst):

- ``solid-body``: Ω(R) = Ω₀ for every particle;
- ``free-vortex``: Ω(R) = α / R², with α = Ω_D · D² so that Ω(D) = Ω_D (``omega`` is Ω_D);
- ``rankine``: a solid core of radius R_core at Ω₀ and a free vortex outside it,
  Ω(R) = Ω₀ (R_core / R)² for R > R_core (continuous at R_core);
- ``orbits``: no flow — each transit's (R, D, φ, Ω) drawn independently over the scene's
  training ranges (:func:`angvel.instrument.sim.sampler.sample_orbits`), the default.

The rotation axis sits at distance D (px) and angle φ (rad) from the beam axis (the probe), so
every orbit is centred at (D cos φ, D sin φ); R varies with where each particle crosses the
probe. The particles that reach the petals are those with |R − D| < r_p + r (r_p the petal
radius, r the particle radius — the band the sampler uses, Sec. 2); for a uniformly seeded flow
the rate at which particles on radius R cross the probe is proportional to the flux through a
radial cut of the probe, |Ω(R)|·R dR, so R is drawn with that density over the band.

Turbulence: each particle's Ω is multiplied by exp(I ξ − I²/2) (mean 1, relative rms ≈ I for
small I, never changes sign), ξ a unit normal that is correlated across successive particles
with correlation time τ: ξ_k = ρ ξ_{k−1} + √(1 − ρ²) η_k, ρ = exp(−Δt/τ), Δt the time between
their arrivals (τ = 0: independent).

The flow's true Ω *at the probe* is Ω(D): the angular velocity of the flow at the beam axis
(Ω₀ for solid-body and for a Rankine vortex whose core holds the probe, Ω_D for a free vortex).
The particles crossing the probe sample Ω(R) over the band, so their mean Ω differs from Ω(D)
where Ω varies with R — the probe's spatial averaging, as for any point probe in a gradient
(:meth:`FlowField.particle_mean_factor`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from angvel.instrument.errors import SceneError

FLOW_KINDS = ("orbits", "solid-body", "free-vortex", "rankine")
#: The keys of a ``[flow]`` table (the arrival keys belong to the scene's FlowSettings).
FLOW_KEYS = ("rate_hz", "min_gap_fraction", "kind", "omega", "axis_D", "axis_phi", "core_radius", "direction",
             "turbulence", "correlation_s", "axis_D_tolerance", "axis_phi_tolerance")
#: Points of the quadrature and of the rejection envelope over the crossing band.
_BAND_POINTS = 2049


@dataclass(frozen=True)
class FlowField:
    """A flow about one rotation axis (module docstring).

    kind: one of :data:`FLOW_KINDS`; omega: rad/s > 0, Ω₀ (solid-body, rankine) or Ω(D)
    (free-vortex), required unless kind is ``orbits``; axis_D: px ≥ 0 and axis_phi: rad, where
    the rotation axis sits from the beam axis; core_radius: R_core of a Rankine vortex, px > 0;
    direction: "ccw" or "cw"; turbulence: relative rms I ≥ 0 of each particle's Ω;
    correlation_s: τ ≥ 0, s, the fluctuation's correlation time across successive particles;
    axis_D_tolerance (px ≥ 0) and axis_phi_tolerance (rad ≥ 0): how well the experiment knows
    where the axis is (half-widths; 0: exactly). The tolerances are the measurement's knowledge,
    not the flow's physics: the simulator puts the axis at (axis_D, axis_phi), and the flow's Ω
    is corrected for the model's bias at that geometry within them
    (:mod:`angvel.instrument.regress.aggregate`). Raises SceneError naming the key for a bad value.
    """

    kind: str = "orbits"
    omega: float | None = None
    axis_D: float = 500.0
    axis_phi: float = math.pi / 4
    core_radius: float = 600.0
    direction: str = "ccw"
    turbulence: float = 0.0
    correlation_s: float = 0.0
    axis_D_tolerance: float = 0.0
    axis_phi_tolerance: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in FLOW_KINDS:
            raise SceneError(f"flow.kind must be one of {', '.join(FLOW_KINDS)}, got {self.kind!r}")
        if self.direction not in ("ccw", "cw"):
            raise SceneError(f"flow.direction must be 'ccw' or 'cw', got {self.direction!r}")
        for key, value, low, strict in (
            ("axis_D", self.axis_D, 0.0, False), ("core_radius", self.core_radius, 0.0, True),
            ("turbulence", self.turbulence, 0.0, False), ("correlation_s", self.correlation_s, 0.0, False),
            ("axis_D_tolerance", self.axis_D_tolerance, 0.0, False),
            ("axis_phi_tolerance", self.axis_phi_tolerance, 0.0, False),
        ):
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                    and (value > low if strict else value >= low)):
                raise SceneError(f"flow.{key} must be a finite number {'>' if strict else '>='} {low:g}, got {value!r}")
        if not (isinstance(self.axis_phi, (int, float)) and math.isfinite(self.axis_phi)):
            raise SceneError(f"flow.axis_phi must be a finite angle in rad, got {self.axis_phi!r}")
        if self.kind == "orbits":
            if self.omega is not None:
                raise SceneError("flow.omega is for a flow about one axis; flow.kind 'orbits' draws Ω "
                                 "over the training range (drop flow.omega or set flow.kind)")
        elif not (isinstance(self.omega, (int, float)) and not isinstance(self.omega, bool)
                  and math.isfinite(self.omega) and self.omega > 0):
            raise SceneError(f"flow.omega must be an angular velocity > 0 rad/s for a {self.kind} flow, "
                             f"got {self.omega!r}")
        if self.kind == "free-vortex" and self.axis_D == 0.0:
            raise SceneError("flow.axis_D must be > 0 px for a free vortex (Ω = α/R² is singular on its axis)")

    @property
    def is_orbits(self) -> bool:
        """True for ``orbits`` (independent draws, no flow about one axis)."""
        return self.kind == "orbits"

    def omega_at(self, R: np.ndarray | float) -> np.ndarray:
        """|Ω(R)|, rad/s, at orbit radius R (px > 0) (module docstring; the Appendix's modes)."""
        if self.is_orbits:
            raise SceneError("a flow of kind 'orbits' has no Ω(R)")
        R = np.asarray(R, dtype=np.float64)
        om = float(self.omega)  # type: ignore[arg-type]  # checked in __post_init__
        if self.kind == "solid-body":
            return np.full_like(R, om)
        if self.kind == "free-vortex":
            return om * (self.axis_D / R) ** 2
        return np.where(R <= self.core_radius, om, om * (self.core_radius / np.maximum(R, 1e-300)) ** 2)

    @property
    def probe_omega(self) -> float:
        """Ω(D), rad/s: the flow's angular velocity at the probe (the truth a measurement of
        this flow is scored against)."""
        if self.is_orbits:
            raise SceneError("a flow of kind 'orbits' has no Ω at the probe")
        return float(self.omega_at(self.axis_D))

    def crossing_band(self, reach: float) -> tuple[float, float]:
        """(R_low, R_high), px: the orbit radii that reach the petals, |R − D| < ``reach``
        (r_p + r), R > 0. Raises SceneError if the band is empty."""
        lo, hi = max(self.axis_D - reach, 1e-6 * max(reach, 1.0)), self.axis_D + reach
        if not hi > lo:
            raise SceneError(f"no orbit about an axis at D = {self.axis_D:g} px reaches the probe (reach {reach:g} px)")
        return lo, hi

    def _band_density(self, reach: float) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = self.crossing_band(reach)
        R = np.linspace(lo, hi, _BAND_POINTS)
        return R, self.omega_at(R) * R  # particle flux through a radial cut at R

    def draw_radii(self, reach: float, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` orbit radii (px) of particles crossing the probe: density ∝ |Ω(R)|·R over
        :meth:`crossing_band` (rejection sampling under the density's maximum)."""
        lo, hi = self.crossing_band(reach)
        _, w = self._band_density(reach)
        w_max = 1.000001 * float(w.max())
        out = np.empty(n)
        filled = 0
        while filled < n:
            m = max(2 * (n - filled), 8)
            R = rng.uniform(lo, hi, size=m)
            keep = R[rng.uniform(0.0, w_max, size=m) < self.omega_at(R) * R]
            take = min(keep.size, n - filled)
            out[filled:filled + take] = keep[:take]
            filled += take
        return out

    def particle_mean_factor(self, reach: float) -> float:
        """E[Ω(R)] over the crossing particles ÷ Ω(D): how far the mean Ω of the particles
        that cross the probe lies from the flow's Ω at the probe (1 for solid-body; > 1 for a
        free vortex, whose inner particles are faster). Trapezoidal quadrature over the band."""
        R, w = self._band_density(reach)
        mean = float(np.trapezoid(w * self.omega_at(R), R) / np.trapezoid(w, R))
        return mean / self.probe_omega

    def describe(self) -> dict:
        """The flow as a ``[flow]`` table's keys (without ``rate_hz``/``min_gap_fraction``)."""
        if self.is_orbits:
            return {"kind": "orbits"}
        return {
            "kind": self.kind, "omega": float(self.omega),  # type: ignore[arg-type]
            "axis_D": float(self.axis_D), "axis_phi": float(self.axis_phi),
            **({"core_radius": float(self.core_radius)} if self.kind == "rankine" else {}),
            "direction": self.direction, "turbulence": float(self.turbulence),
            "correlation_s": float(self.correlation_s),
            # only when stated, so that the content hash of a scene without them is unchanged
            **({"axis_D_tolerance": float(self.axis_D_tolerance)} if self.axis_D_tolerance else {}),
            **({"axis_phi_tolerance": float(self.axis_phi_tolerance)} if self.axis_phi_tolerance else {}),
        }


class Fluctuation:
    """The turbulent factor exp(I ξ − I²/2) of successive particles (module docstring), drawn
    from its own generator: :meth:`factor` at each arrival time t (s, increasing)."""

    def __init__(self, flow: FlowField, rng: np.random.Generator) -> None:
        self.intensity = float(flow.turbulence)
        self.tau = float(flow.correlation_s)
        self.rng = rng
        self._xi: float | None = None
        self._t = 0.0

    def factor(self, t: float) -> float:
        """The factor for a particle arriving at t (s); 1 without turbulence (and no draw)."""
        if self.intensity == 0.0:
            return 1.0
        eta = float(self.rng.standard_normal())
        if self._xi is None or self.tau == 0.0:
            xi = eta
        else:
            rho = math.exp(-max(t - self._t, 0.0) / self.tau)
            xi = rho * self._xi + math.sqrt(1.0 - rho * rho) * eta
        self._xi, self._t = xi, t
        return math.exp(self.intensity * xi - 0.5 * self.intensity ** 2)


def flow_from_table(t: dict) -> FlowField:
    """The :class:`FlowField` of a ``[flow]`` table's flow keys (``kind``, ``omega``,
    ``axis_D``, ``axis_phi``, ``core_radius``, ``direction``, ``turbulence``,
    ``correlation_s``, ``axis_D_tolerance``, ``axis_phi_tolerance``; ``rate_hz`` and ``min_gap_fraction`` are allowed and left to the
    caller); absent keys take their defaults. Raises SceneError naming the key."""
    unknown = sorted(set(t) - set(FLOW_KEYS))
    if unknown:
        raise SceneError(f"unknown key flow.{unknown[0]}; allowed: {', '.join(FLOW_KEYS)}")
    kind = t.get("kind", "orbits")
    if not isinstance(kind, str):
        raise SceneError(f"flow.kind must be a string, got {kind!r}")
    values: dict = {"kind": kind}
    for key in ("omega", "axis_D", "axis_phi", "core_radius", "turbulence", "correlation_s",
                "axis_D_tolerance", "axis_phi_tolerance"):
        if key in t:
            v = t[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise SceneError(f"flow.{key} must be a number, got {v!r}")
            values[key] = float(v)
    if "direction" in t:
        values["direction"] = t["direction"]
    if kind == "orbits":
        extra = sorted(k for k in values if k != "kind")
        if extra:
            raise SceneError(f"flow.{extra[0]} is for a flow about one axis; flow.kind is 'orbits' "
                             f"(set flow.kind to one of {', '.join(FLOW_KINDS[1:])})")
    return FlowField(**values)
