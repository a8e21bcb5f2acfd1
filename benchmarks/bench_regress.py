"""End-to-end speed/accuracy: for each fitter preset and model, bursts/s on one core through
detect + fit + predict, and the average relative uncertainty (paper Fig. 5 metric, bins of
39.5 rad/s, centres ≤ 800 rad/s) — all on the same simulated burst set in one run.

    python benchmarks/bench_regress.py [--bursts 1000] [--seed 77]

The seed must differ from the models' training seeds. Not part of the test suite.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from angvel.instrument.regress.evaluate import fig5_metrics  # noqa: E402
from angvel.instrument.regress.runtime import BUNDLED, OmegaModel, bundled_model_path  # noqa: E402
from angvel.instrument.signal.analysis import analyze_burst  # noqa: E402
from angvel.instrument.signal.detector import DetectorSettings, detect_bursts  # noqa: E402
from angvel.instrument.signal.features import FeatureSchema  # noqa: E402
from angvel.instrument.signal.presets import PRESETS  # noqa: E402
from angvel.instrument.sim.scene import load_scene  # noqa: E402
from angvel.instrument.sim.stream import FlowStream  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bursts", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=77)
    ap.add_argument("--presets", default=",".join(PRESETS))
    args = ap.parse_args()
    scene = load_scene("paper")
    settings = DetectorSettings.for_scene(scene)
    schema = FeatureSchema(8, version=2)  # v1 features are its first 29 columns
    stream = FlowStream(scene, np.random.default_rng(args.seed), n_transits=args.bursts)
    x = stream.read_to_end()
    t0 = time.perf_counter()
    bursts = detect_bursts(x, settings)
    t_detect = time.perf_counter() - t0
    starts = np.array([t.start for t in stream.truth])
    models = {name: OmegaModel(bundled_model_path(name)) for name in BUNDLED}
    print(f"{len(bursts)} bursts from {args.bursts} transits; detection {t_detect / len(bursts) * 1e3:.2f} ms/burst")
    print(f"{'preset':9s} {'model':10s} {'bursts/s':>9s} {'accepted':>9s} {'flagged':>8s} {'avg rel σ':>10s} "
          f"{'linear to':>10s} {'median |err|':>13s}   (unflagged estimates; one core)")
    for pname in args.presets.split(","):
        preset = PRESETS[pname]
        t0 = time.perf_counter()
        res = [analyze_burst(b, scene.fs, schema, preset) for b in bursts]
        t_fit = time.perf_counter() - t0
        acc = [r for r in res if r.accepted]
        true = np.array([abs(stream.truth[max(0, int(np.searchsorted(starts, r.burst.core_stop)) - 1)].omega) for r in acc])
        for mname, model in models.items():
            width = model.n_features
            sets = [np.vstack([r.features, *r.reparam_features])[:, :width] for r in acc]
            t0 = time.perf_counter()
            est = model.estimate(sets)
            t_pred = time.perf_counter() - t0
            pred = np.array([e.omega for e in est])
            sd = np.array([e.omega_std for e in est])
            ok = np.array([not e.flags for e in est])
            total = t_detect + t_fit + t_pred
            m = fig5_metrics(pred[ok], sd[ok], true[ok])
            avg = m["average_relative_uncertainty_50_800"]  # None when no bin holds two bursts
            print(f"{pname:9s} {mname:10s} {len(bursts) / total:9.0f} {len(acc) / len(bursts):9.3f} {1 - ok.mean():8.3f} "
                  f"{'none' if avg is None else f'{100 * avg:.1f}%':>10s} {str(m['limit_of_linearity_rad_s']):>10s} "
                  f"{100 * m['median_relative_error']:12.1f}%")


if __name__ == "__main__":
    main()
