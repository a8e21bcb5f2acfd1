"""Fitter speed/accuracy table: per preset, on the same set of simulated bursts in one run,
bursts/s on one core, acceptance (r² > 0.9, ≤ 2|l| Gaussians), median fit time; acceptance
per Ω range; and the detector's throughput.

    python benchmarks/bench_fit.py [--bursts 600] [--seed 0]

Bursts come from a paper-scene flow (noise σ = 2, arrival rate 20 /s) through the same
detector that live data goes through. Not part of the test suite: compare ratios in one run.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from angvel.instrument.signal.analysis import analyze_burst  # noqa: E402
from angvel.instrument.signal.detector import DetectorSettings, detect_bursts  # noqa: E402
from angvel.instrument.signal.features import FeatureSchema  # noqa: E402
from angvel.instrument.signal.presets import PRESETS  # noqa: E402
from angvel.instrument.sim.scene import load_scene  # noqa: E402
from angvel.instrument.sim.stream import FlowStream  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bursts", type=int, default=600)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--presets", default=",".join(PRESETS))
    args = ap.parse_args()
    scene = load_scene("paper")
    settings = DetectorSettings.for_scene(scene)
    schema = FeatureSchema(8)
    stream = FlowStream(scene, np.random.default_rng(args.seed), n_transits=args.bursts)
    x = stream.read_to_end()
    t0 = time.perf_counter()
    bursts = detect_bursts(x, settings)
    t_det = time.perf_counter() - t0
    ok = [b for b in bursts if b.ok]
    # Ω of each burst from the truth table (the transit its core overlaps)
    starts = np.array([t.start for t in stream.truth])
    omega = []
    for b in ok:
        k = int(np.searchsorted(starts, b.core_stop) - 1)
        omega.append(abs(stream.truth[max(k, 0)].omega))
    omega = np.array(omega)
    print(f"detector: {x.size / t_det / 1e6:.1f} MS/s ({x.size / scene.fs / t_det:.0f}x real time at "
          f"{scene.fs / 1e3:g} kS/s); {len(bursts)} bursts from {len(stream.truth)} transits, {len(ok)} to fit")
    print()
    edges = [50, 100, 200, 400, 800, 1040]
    head = f"{'preset':9s} {'bursts/s':>9s} {'accept':>7s} {'median ms':>9s} {'mean K':>6s}  " + " ".join(
        f"{f'Ω {a}-{b}':>11s}" for a, b in zip(edges[:-1], edges[1:])
    )
    print(head)
    print("-" * len(head))
    for name in args.presets.split(","):
        preset = PRESETS[name]
        dt = float("inf")
        for _ in range(2):  # best of two passes: the machine is shared
            t0 = time.perf_counter()
            res = [analyze_burst(b, scene.fs, schema, preset) for b in ok]
            dt = min(dt, time.perf_counter() - t0)
        acc = np.array([r.accepted for r in res])
        med = np.median([r.fit.seconds for r in res]) * 1e3
        k = np.mean([r.fit.n_gaussians for r in res if r.accepted])
        per = []
        for a, b in zip(edges[:-1], edges[1:]):
            sel = (omega >= a) & (omega < b)
            per.append(f"{acc[sel].mean():11.3f}" if sel.any() else f"{'-':>11s}")
        print(f"{name:9s} {len(ok) / dt:9.0f} {acc.mean():7.3f} {med:9.2f} {k:6.2f}  " + " ".join(per))


if __name__ == "__main__":
    main()
