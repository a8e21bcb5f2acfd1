"""The paper's training-range sampler (Sec. 2 and 4.2): orbits drawn over a scene's ranges.

Orbit centres (D, φ) are uniform in area over the annular sector D0 ≤ D ≤ D1, φ0 ≤ φ ≤ φ1;
|Ω| is uniform over its range; R is uniform over its range intersected, when the scene asks
for it, with D − r_p − r < R < D + r_p + r (r_p = w0·sqrt((|l|+1)/2)), so that every orbit
crosses the petals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from angvel.instrument.errors import SceneError
from angvel.instrument.sim.scene import Scene
from angvel.instrument.sim.trajectory import ArcTrajectory


@dataclass(frozen=True)
class OrbitSet:
    """n orbits as arrays: R, D (px), phi (rad), omega (rad/s, signed: > 0 counter-clockwise)."""

    R: np.ndarray
    D: np.ndarray
    phi: np.ndarray
    omega: np.ndarray

    def __len__(self) -> int:
        return int(self.R.size)

    def subset(self, index: slice | np.ndarray) -> "OrbitSet":
        """The orbits selected by ``index`` (a slice, an index array or a boolean mask)."""
        return OrbitSet(self.R[index], self.D[index], self.phi[index], self.omega[index])

    def trajectory(self, k: int) -> ArcTrajectory:
        """The k-th orbit as an :class:`ArcTrajectory`."""
        return ArcTrajectory(
            R=float(self.R[k]), D=float(self.D[k]), phi=float(self.phi[k]), omega=float(self.omega[k])
        )

    def trajectories(self) -> list[ArcTrajectory]:
        """All orbits as trajectories."""
        return [self.trajectory(k) for k in range(len(self))]


def probe_reach(scene: Scene) -> float:
    """r_p + r, px: an orbit about a centre at distance D reaches the petals when
    |R − D| < r_p + r (Sec. 2; r_p the beam's petal radius, r the particle radius)."""
    return float(scene.beam.petal_radius + scene.particle.radius)  # type: ignore[attr-defined]


def R_bounds(scene: Scene, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Allowed (low, high) orbit radius in px at orbit-centre distance D (px) for ``scene``."""
    t = scene.training
    lo = np.full_like(np.asarray(D, dtype=np.float64), t.R[0])
    hi = np.full_like(lo, t.R[1])
    if t.constrain_R:
        reach = probe_reach(scene)
        lo = np.maximum(lo, D - reach)
        hi = np.minimum(hi, D + reach)
    return lo, hi


def sample_orbits(scene: Scene, n: int, rng: np.random.Generator) -> OrbitSet:
    """Draw ``n`` orbits over ``scene``'s training ranges with ``rng``.

    Raises SceneError if the ranges admit no orbit (e.g. an R range that never meets the
    constraint band at any D).
    """
    if not isinstance(rng, np.random.Generator):
        raise SceneError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if n < 0:
        raise SceneError(f"number of orbits must be >= 0, got {n}")
    t = scene.training
    D = np.empty(n)
    R = np.empty(n)
    todo = np.arange(n)
    for _ in range(1000):
        if todo.size == 0:
            break
        m = todo.size
        d = np.sqrt(rng.uniform(t.D[0] ** 2, t.D[1] ** 2, size=m))
        lo, hi = R_bounds(scene, d)
        ok = lo < hi
        r = lo + rng.uniform(0.0, 1.0, size=m) * (hi - lo)
        D[todo[ok]] = d[ok]
        R[todo[ok]] = r[ok]
        todo = todo[~ok]
    if todo.size:
        raise SceneError(
            f"training ranges of scene {scene.name!r} admit (almost) no orbit: "
            f"R {list(t.R)} never meets D ± (r_p + r) for D in {list(t.D)}"
        )
    phi = rng.uniform(t.phi[0], t.phi[1], size=n)
    omega = rng.uniform(t.omega[0], t.omega[1], size=n)
    if t.direction == "cw":
        omega = -omega
    elif t.direction == "both":
        omega = np.where(rng.uniform(size=n) < 0.5, omega, -omega)
    return OrbitSet(R=R, D=D, phi=phi, omega=omega)
