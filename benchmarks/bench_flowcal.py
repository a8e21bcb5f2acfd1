"""How much the stated flow's calibration moves with its own simulation: one run's mean
estimate calibrated through points simulated with several seeds. The spread of the flow's Ω
over the seeds is the calibration's own error, to compare with the u_sim each one claims.

    python benchmarks/bench_flowcal.py --flow free-vortex --mean 436.9 [--omega 400]
        [--model default] [--seeds 0,1,2,3,4] [--transits 1000] [--cache DIR]

``--mean`` is a run's mean unflagged estimate carried to the probe by the flow's law (``flow.omega_mean``
of ``angvel measure --json``, the statistic the points average: instrument/regress/flowcal.py);
the flow is the paper scene's with the stated kind and Ω, as the virtual bench declares it.
Not part of the test suite; about 4 s a point on 2 cores.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from angvel.instrument.regress.flowcal import DEFAULT_TRANSITS, FlowSimulation, calibrate
from angvel.instrument.regress.runtime import resolve_model
from angvel.instrument.sim.scene import load_scene


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--flow", default="solid-body", choices=("solid-body", "free-vortex", "rankine"))
    ap.add_argument("--mean", type=float, required=True, help="the run's mean unflagged estimate, rad/s")
    ap.add_argument("--omega", type=float, default=400.0, help="the stated Ω at the probe, rad/s (default 400)")
    ap.add_argument("--model", default="default")
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--transits", type=int, default=DEFAULT_TRANSITS)
    ap.add_argument("--cache", type=Path, default=None, help="keep the points here (default: none kept)")
    args = ap.parse_args()

    paper = load_scene("paper")
    scene = paper.with_flow({"kind": args.flow, "omega": args.omega})
    model = resolve_model(args.model)
    print(f"{args.flow} at {args.omega:g} rad/s, model {args.model}, run mean {args.mean:g} rad/s, "
          f"{args.transits} transits a point")
    print(f"{'seed':>5} {'Ω rad/s':>9} {'u_sim %':>8} {'dΩ̄/dΩ':>7} {'points':>7} {'s':>6}  points (Ω: mean estimate)")
    omegas = []
    for seed in (int(s) for s in args.seeds.split(",")):
        sim = FlowSimulation(model, scene, paper, "fast", n_transits=args.transits, seed=seed, cache_dir=args.cache)
        t0 = time.perf_counter()
        cal = calibrate(args.mean, sim.point, sim.point(args.omega), args.flow)
        omegas.append(cal.omega)
        pts = ", ".join(f"{p.omega:g}: {p.mean:.1f}" for p in cal.points)
        print(f"{seed:>5} {cal.omega:9.2f} {100 * cal.u_sim:8.2f} {1 / cal.slope:7.3f} {len(cal.points):>7} "
              f"{time.perf_counter() - t0:6.1f}  {pts}")
    if len(omegas) > 1:
        m, sd = statistics.fmean(omegas), statistics.stdev(omegas)
        print(f"over the seeds: mean {m:.2f} rad/s, std {sd:.2f} rad/s ({100 * sd / m:.2f} %)")


if __name__ == "__main__":
    main()
