"""Simulator speed: paper-scene bursts per second on one core, and the time to build the
blurred field next to naive implementations of the same disc sum, measured in one run.

    python benchmarks/bench_sim.py [--bursts 20000] [--seed 0]

Prints a table. Not part of the test suite (timings on shared machines are noisy: compare
the ratios within one run).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from angvel.instrument.sim.field import build_field  # noqa: E402
from angvel.instrument.sim.particle import blur_by_disc_naive, disc_kernel  # noqa: E402
from angvel.instrument.sim.sampler import sample_orbits  # noqa: E402
from angvel.instrument.sim.scene import load_scene  # noqa: E402
from angvel.instrument.sim.simulator import Simulator  # noqa: E402


def best_of(fn, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def shift_and_add(intensity: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """The disc sum as one shifted copy of the grid per kernel pixel (vectorized but naive)."""
    h, w = intensity.shape
    half = kernel.shape[0] // 2
    padded = np.zeros((h + 2 * half, w + 2 * half))
    padded[half : half + h, half : half + w] = intensity
    out = np.zeros_like(intensity)
    for i, j in zip(*np.nonzero(kernel)):
        out += kernel[i, j] * padded[i : i + h, j : j + w]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bursts", type=int, default=20_000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    scene = load_scene("paper")
    rows = []

    t_build = best_of(lambda: build_field(scene.beam, scene.particle, scene.grid))
    rows.append(("blurred field, FFT (986 x 616 px, r = 20 px)", f"{t_build * 1e3:.1f} ms"))
    fld = build_field(scene.beam, scene.particle, scene.grid)
    x, y = scene.grid.pixel_centres()
    intensity = scene.beam.intensity(x[np.newaxis, :], y[:, np.newaxis])
    kernel = disc_kernel(scene.particle.radius)
    t_shift = best_of(lambda: shift_and_add(intensity, kernel), repeat=1)
    ref = shift_and_add(intensity, kernel)
    rows.append(("blurred field, shift-and-add over the disc", f"{t_shift * 1e3:.1f} ms  ({t_shift / t_build:.0f}x FFT)"))
    rng = np.random.default_rng(args.seed)
    n_px = 500
    rr = rng.integers(0, scene.grid.height, n_px)
    cc = rng.integers(0, scene.grid.width, n_px)
    t0 = time.perf_counter()
    blur_by_disc_naive(intensity, kernel, rr, cc)
    per_px = (time.perf_counter() - t0) / n_px
    full = per_px * intensity.size
    rows.append(("blurred field, per-pixel Python loop (extrapolated)", f"{full:.0f} s  ({full / t_build:.0f}x FFT)"))
    rows.append(("max |FFT - shift-and-add| / peak", f"{np.max(np.abs(fld.values - ref)) / fld.peak:.1e}"))

    sim = Simulator(scene)
    sim.field
    orbits = sample_orbits(scene, args.bursts, np.random.default_rng(args.seed))
    trajectories = orbits.trajectories()
    n = 0
    t0 = time.perf_counter()
    for tr in trajectories:
        n += sim.clean_power(tr)[1].size
    t_single = time.perf_counter() - t0
    rows.append(("bursts/s, one transit per call (noise-free)", f"{args.bursts / t_single:,.0f}"))
    t_batch = best_of(lambda: sim.clean_power_batch(orbits), repeat=2)
    rows.append(("bursts/s, batched (clean_power_batch)", f"{args.bursts / t_batch:,.0f}"))
    noise_rng = np.random.default_rng(args.seed + 1)
    t0 = time.perf_counter()
    for tr in trajectories:
        sim.transit(tr, rng=noise_rng)
    t_noisy = time.perf_counter() - t0
    rows.append(("bursts/s, Simulator.transit with detector noise", f"{args.bursts / t_noisy:,.0f}"))
    rows.append(("mean samples per paper-scene burst", f"{n / args.bursts:.0f}"))

    width = max(len(r[0]) for r in rows)
    print(f"{'measurement':<{width}}  value")
    print("-" * (width + 30))
    for name, value in rows:
        print(f"{name:<{width}}  {value}")


if __name__ == "__main__":
    main()
