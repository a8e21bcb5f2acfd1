"""Add a feature density (the `features unlike the training set` flag) to an existing model card.

For models trained before `angvel train` wrote one. The density is fitted on the features of a
regenerated part of the model's own training set (same scene, preset, schema, parameterizations
and seed), split by burst 80/20: the threshold is the 99.5 % quantile of the held-back fifth.

    angvel dataset --scene paper --n-bursts 20000 --seed 3 --preset fast --reparam 3 \\
        --schema-version 2 --out paper_v2_s3_20k.h5
    python benchmarks/card_density.py models/default.onnx paper_v2_s3_20k.h5
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from angvel.instrument.regress.dataset import load_dataset
from angvel.instrument.regress.envelope import feature_density
from angvel.instrument.regress.onnx_graph import FeatureTransform
from angvel.instrument.regress.train import split_by_burst


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", help="the model's .onnx (its .json card is updated)")
    ap.add_argument("dataset", help="a regenerated part of the model's training set (.h5)")
    ap.add_argument("--seed", type=int, default=0, help="of the 80/20 split by burst")
    args = ap.parse_args(argv)
    card_path = Path(args.model).with_suffix(".json")
    card = json.loads(card_path.read_text())
    ts = load_dataset(args.dataset)
    if ts.schema != card["schema"]:
        print(f"the set has schema {ts.schema}, the model {card['schema']}", file=sys.stderr)
        return 2
    spec = card["dataset"]["spec"]
    for key in ("preset", "n_reparam"):
        if ts.spec.get(key) != spec.get(key):
            print(f"the set's {key} is {ts.spec.get(key)!r}, the model was trained with {spec.get(key)!r}", file=sys.stderr)
            return 2
    transform = FeatureTransform.from_card(card["transform"])
    tr, va = split_by_burst(ts.burst, 0.2, np.random.default_rng(args.seed))
    dens = feature_density(transform.apply(ts.features[tr]), transform.apply(ts.features[va]))
    card["feature_density"] = dens.to_card()
    card["feature_density_source"] = (
        f"{Path(args.dataset).name}: {int(tr.sum())} training / {int(va.sum())} validation parameterizations "
        f"(split by burst, seed {args.seed}), added after training by benchmarks/card_density.py"
    )
    card_path.write_text(json.dumps(card, indent=2) + "\n")
    print(f"{card_path}: threshold d² = {dens.threshold:.1f} at the {100 * dens.quantile:.1f} % quantile "
          f"({ts.features.shape[1]} features)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
