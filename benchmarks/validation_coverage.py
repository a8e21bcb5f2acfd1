"""±σ_Ω coverage of a model told its conditions, on the validation split of its own training
(reproduced: ``angvel train``'s split by burst with seed 0), binned by fifths of each condition,
of peak SNR, of σ_Ω/Ω and of true Ω — told everything and told nothing. A calibrated σ_Ω
covers about 68 % in every bin; a bin far above it is where σ_Ω says more than the error.

    python benchmarks/validation_coverage.py --model models/default.onnx \\
        lab_c_s11.h5 lab_c_s21.h5 lab_c_s22.h5 lab_c_s23.h5 lab_c_s24.h5 lab_c_s25.h5

(the training sets of the model, made by the commands in models/README.md). Prints one table
per case. Needs the ``train`` extra (onnx).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def fifths(values: np.ndarray, covered: np.ndarray) -> str | None:
    """'[lower edge] coverage' for the five quantile bins of ``values`` (None if it is constant)."""
    if np.unique(values).size < 3:
        return None
    edges = np.quantile(values, np.linspace(0, 1, 6))
    b = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, 4)
    return " ".join(f"[{edges[i]:.3g}] {covered[b == i].mean():.3f}" for i in range(5))


def main() -> None:
    import onnx

    from angvel.instrument.regress.conditions import ConditionInputs
    from angvel.instrument.regress.dataset import combine_training_sets, first_parameterizations, load_dataset
    from angvel.instrument.regress.train import aggregate_by_burst, run_onnx, split_by_burst

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sets", nargs="+", help="the model's training sets (.h5)")
    ap.add_argument("--model", required=True, help="the model's .onnx (its card beside it)")
    ap.add_argument("--parameterizations", type=int, default=1)
    args = ap.parse_args()
    path = Path(args.model)
    card = json.loads(path.with_suffix(".json").read_text())
    if "conditions" not in card:
        raise SystemExit(f"{path}: not a model told its conditions")
    ts = combine_training_sets([first_parameterizations(load_dataset(p), args.parameterizations) for p in args.sets],
                               args.sets)
    _, va = split_by_burst(ts.burst, 0.2, np.random.default_rng(0))  # train_model's split, seed 0
    cond = ConditionInputs.from_card(card["conditions"])
    raw = np.stack([ts.conditions[c] for c in cond.names], axis=1)[va]
    x = ts.features[va]
    snr = x[:, card["feature_names"].index("peak_snr")]
    model = onnx.load(str(path))
    for case, told in (("told everything", 1.0), ("told nothing", 0.0)):
        om, sd, _ = run_onnx(model, x, cond.masked(raw, np.full(raw.shape, told)))
        _, om_b, sd_b, rows = aggregate_by_burst(ts.burst[va], om, sd, average=True)
        true = np.abs(ts.omega[va][rows])
        covered = np.abs(om_b - true) <= sd_b
        print(f"{case}: coverage {covered.mean():.3f} over {covered.size} validation bursts")
        columns = {n: raw[rows, j] for j, n in enumerate(cond.names)}
        columns |= {"peak SNR": snr[rows], "σ_Ω/Ω": sd_b / om_b, "Ω (rad/s)": true}
        for name, v in columns.items():
            line = fifths(v, covered)
            print(f"  {name:16s} {'constant' if line is None else line}")


if __name__ == "__main__":
    main()
