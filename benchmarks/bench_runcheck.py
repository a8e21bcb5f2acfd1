"""What the run check costs per burst on the live path, with and without the card's radius probe
and with a stated flow's shapes to compare, beside what the model's own prediction of one burst
costs — all in one run, one thread.

    python benchmarks/bench_runcheck.py [--bursts 3000] [--seed 5]

The live worker judges every estimated burst as it comes (`worker._judge_run`): it reads the
radius probe on the burst's one feature row (an onnxruntime call) and adds the summary to the
window. Not part of the test suite.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from angvel.instrument.regress.runcheck import (  # noqa: E402
    FlowShape,
    ModelExpectation,
    RunCheck,
    burst_summary,
)
from angvel.instrument.regress.runtime import resolve_model  # noqa: E402
from angvel.instrument.sim.scene import load_scene  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bursts", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=5)
    args = ap.parse_args()
    model = resolve_model("default")
    names = model.card["feature_names"]
    rng = np.random.default_rng(args.seed)
    # rows spread like the training set's (the costs do not depend on the values)
    lo = np.array([model.card["feature_ranges"].get(n, [0.0, 1.0])[0] for n in names], dtype=np.float64)
    rows = np.abs(rng.normal(0.0, 1.0, (args.bursts, len(names)))) * 1e-3 + np.maximum(lo, 0.0)
    with_probe = ModelExpectation.from_card(model.card, load_scene("paper"))
    without = replace(with_probe, radius_probe=None)
    shaped = with_probe.for_flow(0.1, 1000, "solid-body", FlowShape.of(rows[:1000], names))

    class Burst:  # what burst_summary reads of a detected burst
        noise_sigma, core_start, core_stop = 2.0, 0, 500

    class Result:
        burst = Burst()
        features = rows[0]

    def per_burst(fn) -> float:
        t0 = time.perf_counter()
        for i in range(args.bursts):
            fn(i)
        return (time.perf_counter() - t0) / args.bursts

    def judge(expect: ModelExpectation):
        check = RunCheck(expect)

        def one(i: int) -> None:
            Result.features = rows[i]
            check.add(burst_summary(Result(), names, False, False, expect))
        return one

    t_predict = per_burst(lambda i: model.predict_rows(rows[i : i + 1]))
    t_without = per_burst(judge(without))
    t_with = per_burst(judge(with_probe))
    t_shaped = per_burst(judge(shaped))
    print(f"{args.bursts} bursts, one at a time, one thread")
    print(f"{'step':<44s} {'µs/burst':>9s}")
    print(f"{'Ω model, one row (predict_rows)':<44s} {1e6 * t_predict:9.1f}")
    print(f"{'run check without the radius probe':<44s} {1e6 * t_without:9.1f}")
    print(f"{'run check with the radius probe':<44s} {1e6 * t_with:9.1f}")
    print(f"{'run check with the probe and a flow shape':<44s} {1e6 * t_shaped:9.1f}")
    print(f"{'the probe, per burst':<44s} {1e6 * (t_with - t_without):9.1f}")
    print(f"{'the shape comparison, per burst':<44s} {1e6 * (t_shaped - t_with):9.1f}")


if __name__ == "__main__":
    main()
