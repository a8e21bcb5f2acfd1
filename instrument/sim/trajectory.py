"""Particle trajectories in the beam frame (px, s): circular arcs and straight lines.

An arc (paper Fig. 2a) has its centre at (D, φ) from the beam axis, radius R and angular
velocity Ω (rad/s; Ω > 0 is counter-clockwise). A line is the R → ∞ tangent of an arc
(paper Fig. 7). A *pass* is the stretch of a trajectory during which the particle centre is
on the grid; a transit is sampled from the moment the particle enters the grid until it
leaves it.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass

import numpy as np

from angvel.instrument.checks import finite_float, nonnegative_float, positive_float
from angvel.instrument.errors import ParameterError
from angvel.instrument.sim.grid import Grid

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class GridPass:
    """One pass of a trajectory over the grid.

    start: the trajectory parameter at entry (θ in rad for arcs, path length in px for
    lines); duration: s, from entry to exit; full_orbit: True when an arc never leaves the
    grid (the pass is then one revolution, starting farthest from the beam axis).
    """

    start: float
    duration: float
    full_orbit: bool = False


class Trajectory(abc.ABC):
    """A particle path x(t), y(t) in the beam frame."""

    @property
    @abc.abstractmethod
    def speed(self) -> float:
        """Speed along the path, px/s."""

    @abc.abstractmethod
    def grid_pass(self, grid: Grid) -> GridPass | None:
        """The pass over ``grid`` that comes closest to the beam axis, or None if the path
        never reaches the grid."""

    @abc.abstractmethod
    def positions(self, gp: GridPass, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Beam-frame ``(x, y)`` in px at times ``t`` (s) after entering the grid on ``gp``."""

    @abc.abstractmethod
    def describe(self) -> dict:
        """The trajectory's parameters as a plain dict."""


def _circle_grid_intervals(cx: float, cy: float, R: float, grid: Grid) -> list[tuple[float, float]]:
    """Angular intervals [a, b] (rad, b > a, a in [0, 2π)) of a circle inside the grid.

    Returns [(0, 2π)] when the circle lies wholly inside and [] when it never enters.
    """
    hx, hy = grid.half_width, grid.half_height
    cuts: list[float] = []
    for edge in (-hx, hx):
        c = (edge - cx) / R
        if -1.0 <= c <= 1.0:
            a = math.acos(c)
            cuts += [a, -a]
    for edge in (-hy, hy):
        s = (edge - cy) / R
        if -1.0 <= s <= 1.0:
            a = math.asin(s)
            cuts += [a, math.pi - a]
    cuts = sorted({c % _TWO_PI for c in cuts})

    def inside(theta: float) -> bool:
        return abs(cx + R * math.cos(theta)) <= hx and abs(cy + R * math.sin(theta)) <= hy

    if not cuts:
        return [(0.0, _TWO_PI)] if inside(0.0) else []
    arcs = []
    for k, a in enumerate(cuts):
        b = cuts[k + 1] if k + 1 < len(cuts) else cuts[0] + _TWO_PI
        if b - a > 0 and inside(0.5 * (a + b)):
            arcs.append((a, b))
    # Join an arc that runs through θ = 0 with its continuation.
    if len(arcs) >= 2 and math.isclose(arcs[-1][1] - _TWO_PI, arcs[0][0], abs_tol=1e-12):
        first = arcs.pop(0)
        last = arcs.pop()
        arcs.append((last[0], first[1] + _TWO_PI))
    return arcs


def _angle_in(theta: float, a: float, b: float) -> bool:
    return (theta - a) % _TWO_PI <= b - a


@dataclass(frozen=True)
class ArcTrajectory(Trajectory):
    """Circular orbit: centre (D cos φ, D sin φ), radius R, angular velocity Ω.

    R: px (> 0); D: px (≥ 0); phi: rad; omega: rad/s (non-zero, sign = direction,
    > 0 counter-clockwise). Raises ParameterError for values out of range or not finite.
    """

    R: float
    D: float
    phi: float
    omega: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "R", positive_float("R", self.R))
        object.__setattr__(self, "D", nonnegative_float("D", self.D))
        object.__setattr__(self, "phi", finite_float("phi", self.phi))
        om = finite_float("omega", self.omega)
        if om == 0.0:
            raise ParameterError("omega must be non-zero (its sign gives the direction), got 0")
        object.__setattr__(self, "omega", om)

    @classmethod
    def through_point(
        cls, x: float, y: float, heading: float, speed: float, R: float
    ) -> "ArcTrajectory":
        """The counter-clockwise arc of radius R (px) through (x, y) (px) whose velocity there
        has direction ``heading`` (rad) and magnitude ``speed`` (px/s): Ω = V / R."""
        speed = positive_float("speed", speed)
        R = positive_float("R", R)
        # The centre of a counter-clockwise orbit lies to the left of the velocity.
        cx = x - R * math.sin(heading)
        cy = y + R * math.cos(heading)
        return cls(R=R, D=math.hypot(cx, cy), phi=math.atan2(cy, cx), omega=speed / R)

    @property
    def centre(self) -> tuple[float, float]:
        """Orbit centre (x, y), px."""
        return self.D * math.cos(self.phi), self.D * math.sin(self.phi)

    @property
    def speed(self) -> float:
        return abs(self.omega) * self.R

    @property
    def direction(self) -> int:
        """+1 counter-clockwise, −1 clockwise."""
        return 1 if self.omega > 0 else -1

    def grid_pass(self, grid: Grid) -> GridPass | None:
        cx, cy = self.centre
        arcs = _circle_grid_intervals(cx, cy, self.R, grid)
        if not arcs:
            return None
        nearest = math.atan2(-cy, -cx)  # the point of the circle closest to the beam axis
        if arcs == [(0.0, _TWO_PI)]:
            start = nearest + math.pi
            return GridPass(start=start, duration=_TWO_PI / abs(self.omega), full_orbit=True)

        def distance(arc: tuple[float, float]) -> float:
            a, b = arc
            if _angle_in(nearest, a, b):
                return abs(self.D - self.R)
            return min(
                math.hypot(cx + self.R * math.cos(t), cy + self.R * math.sin(t)) for t in (a, b)
            )

        a, b = min(arcs, key=distance)
        start = a if self.omega > 0 else b
        return GridPass(start=start, duration=(b - a) / abs(self.omega))

    def positions(self, gp: GridPass, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cx, cy = self.centre
        theta = gp.start + self.omega * np.asarray(t, dtype=np.float64)
        return cx + self.R * np.cos(theta), cy + self.R * np.sin(theta)

    def describe(self) -> dict:
        return {"kind": "arc", "R": self.R, "D": self.D, "phi": self.phi, "omega": self.omega}


@dataclass(frozen=True)
class LineTrajectory(Trajectory):
    """Straight path through the point (x0, y0) px with direction ``heading`` (rad) at
    ``speed`` px/s — the tangent R → ∞ of an arc."""

    x0: float
    y0: float
    heading: float
    line_speed: float

    def __post_init__(self) -> None:
        for name in ("x0", "y0", "heading"):
            object.__setattr__(self, name, finite_float(name, getattr(self, name)))
        object.__setattr__(self, "line_speed", positive_float("speed", self.line_speed))

    @property
    def speed(self) -> float:
        return self.line_speed

    def grid_pass(self, grid: Grid) -> GridPass | None:
        # Liang–Barsky clipping of the infinite line s ↦ p0 + s·u to the grid rectangle.
        ux, uy = math.cos(self.heading), math.sin(self.heading)
        lo, hi = -math.inf, math.inf
        for p, u, h in ((self.x0, ux, grid.half_width), (self.y0, uy, grid.half_height)):
            if abs(u) < 1e-15:
                if abs(p) > h:
                    return None
                continue
            s1, s2 = (-h - p) / u, (h - p) / u
            lo, hi = max(lo, min(s1, s2)), min(hi, max(s1, s2))
        if hi < lo:
            return None
        return GridPass(start=lo, duration=(hi - lo) / self.line_speed)

    def positions(self, gp: GridPass, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = gp.start + self.line_speed * np.asarray(t, dtype=np.float64)
        return self.x0 + s * math.cos(self.heading), self.y0 + s * math.sin(self.heading)

    def describe(self) -> dict:
        return {
            "kind": "line",
            "x0": self.x0,
            "y0": self.y0,
            "heading": self.heading,
            "speed": self.line_speed,
        }
