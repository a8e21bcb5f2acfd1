"""Fitter presets: how much accuracy to buy with time. Presets are data; ``angvel analyze
--help`` lists them, and ``benchmarks/bench_fit.py`` measures their speed and acceptance."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from angvel.instrument.errors import ParameterError


@dataclass(frozen=True)
class FitPreset:
    """Parameters of the sequential multi-Gaussian fit (paper Sec. 4.1.2).

    warm_start: each refit starts from the previous fit plus the new Gaussian (fast); False
    restarts from the peak seeds as the paper did. max_nfev: function evaluations per fit;
    tol: ftol = xtol of scipy's least_squares; max_points: longer bursts are block-averaged
    to at most this many points (noise is reduced by the same average); n_reparam: number
    of parameterizations of each burst with different random tails (paper: up to three);
    residual_factor: add Gaussians while the residual RMS exceeds this × the noise σ
    (paper: 1.1; feature schemas v1, v2 — v3 always fits 2|l|); model_floor: relative
    residual RMS below which the sum of Gaussians is taken to have converged even on a
    noise-free burst (v1, v2); seed_prominence: smallest prominence (relative to the peak)
    of a seed peak (v1, v2 also ask for 3 σ of the smoothed copy); bounded: keep centres and widths in a
    box (trust-region reflective) instead of unbounded Levenberg–Marquardt;
    gaussians_per_round: Gaussians added per refit (the paper: 1).
    """

    name: str
    description: str
    warm_start: bool
    max_nfev: int
    tol: float
    max_points: int
    n_reparam: int
    residual_factor: float = 1.1
    model_floor: float = 1e-3
    seed_prominence: float = 0.05
    bounded: bool = False
    gaussians_per_round: int = 1

    def as_dict(self) -> dict:
        """The preset as a plain dict (for result files and model cards)."""
        return asdict(self)


PRESETS: dict[str, FitPreset] = {
    p.name: p
    for p in (
        FitPreset(
            name="fast",
            description="warm-started refits adding up to 4 Gaussians each, tolerances 5e-3, bursts averaged to <= 48 points",
            warm_start=True,
            max_nfev=15,
            tol=5e-3,
            max_points=48,
            n_reparam=1,
            gaussians_per_round=4,
            seed_prominence=0.03,
        ),
        FitPreset(
            name="balanced",
            description="warm-started refits adding up to 2 Gaussians each, tolerances 1e-4, bursts averaged to <= 150 points",
            warm_start=True,
            max_nfev=100,
            tol=1e-4,
            max_points=150,
            n_reparam=1,
            gaussians_per_round=2,
            seed_prominence=0.03,
        ),
        FitPreset(
            name="accurate",
            description="the paper's restarts from the peak seeds, tolerances 1e-8, up to 4000 points, 3 parameterizations",
            warm_start=False,
            max_nfev=1000,
            tol=1e-8,
            max_points=4000,
            n_reparam=3,
            bounded=True,
        ),
    )
}


def get_preset(name: str) -> FitPreset:
    """The preset called ``name``; raises ParameterError listing the known ones."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ParameterError(f"unknown fitter preset {name!r}; known: {', '.join(PRESETS)}") from None


def describe_presets() -> str:
    """One line per preset, for --help."""
    return "\n".join(f"  {p.name:9s} {p.description}" for p in PRESETS.values())
