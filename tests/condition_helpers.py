"""Per-transit conditions drawn as paper-lab draws them, for the synthetic training sets of the
tests of networks told a run's conditions (the radius probe, the Ω model)."""

from __future__ import annotations

import math

import numpy as np


def paper_lab_conditions(radius: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """The truth table's condition columns for transits of tracer ``radius`` (px, one per
    transit): noise σ, gain, offset, beam imperfections and pixel snap over paper-lab's ranges."""
    n = radius.size
    return {
        "particle_radius": radius, "noise_std": np.exp(rng.uniform(0.0, math.log(8.0), n)),
        "gain": np.exp(rng.uniform(math.log(0.4), math.log(2.5), n)), "offset": rng.uniform(-20, 20, n),
        "waist": rng.uniform(0.96, 1.04, n), "imbalance": np.exp(rng.uniform(-0.1, 0.1, n)),
        "phase_error": rng.uniform(-0.1, 0.1, n), "ellipticity": rng.uniform(1.0, 1.06, n),
        "ellipticity_angle": rng.uniform(0, math.pi, n), "pedestal": rng.uniform(0.0, 0.05, n),
        "pixel_snap": (rng.random(n) < 0.25).astype(float),
    }
