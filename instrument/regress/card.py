"""Model cards: the JSON beside each ONNX model (what it was trained on, how to trust it)."""

from __future__ import annotations

import datetime as _dt
import importlib.metadata
import json
import platform
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from angvel.instrument import __version__
from angvel.instrument.errors import AngvelError
from angvel.instrument.regress.dataset import TrainingSet
from angvel.instrument.regress.envelope import scene_envelope
from angvel.instrument.regress.errors import DatasetError
from angvel.instrument.sim.scene import scene_from_dict
from angvel.instrument.signal.features import FeatureSchema


def software_versions() -> dict:
    """Versions of the packages that made a model."""
    out = {"angvel": __version__, "python": platform.python_version()}
    for pkg in ("numpy", "scipy", "torch", "onnx", "onnxruntime"):
        try:
            out[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            pass
    return out


def make_card(name: str, ts: TrainingSet, train_card: dict, command: str, dataset_path: str | Sequence[str]) -> dict:
    """The model card of a model trained on ``ts``."""
    schema = FeatureSchema.from_id(ts.schema)
    names = schema.names
    col = {n: ts.features[:, i] for i, n in enumerate(names)}
    q = lambda v: [float(np.quantile(v, 0.001)), float(np.quantile(v, 0.999))]  # noqa: E731
    span = lambda v: [float(np.min(v)), float(np.max(v))]  # noqa: E731
    scene = ts.scene
    card = {
        "name": name,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "command": command,
        "schema": ts.schema,
        "feature_names": names,
        "scene": {"name": scene.get("name"), "hash": ts.scene_hash, "parameters": scene},
        "training_ranges": {k: scene["training"][k] for k in ("omega", "R", "D", "phi")},
        "critical_radius": scene["training"]["critical_radius"],
        "feature_ranges": {
            "duration_10_90": q(col["duration_10_90"]),
            "peak_snr": q(col["peak_snr"]),
            "n_samples": q(ts.core_samples),
        },
        # the run check's ranges (instrument/regress/runcheck.py): all the training set spans
        "feature_support": {
            "duration_10_90": span(col["duration_10_90"]),
            "peak_snr": span(col["peak_snr"]),
            "n_samples": span(ts.core_samples),
        },
        "dataset": {
            "file": (Path(dataset_path).name if isinstance(dataset_path, (str, Path))
                     else ", ".join(Path(p).name for p in dataset_path)),
            "spec": ts.spec,
            "n_transits": ts.n_transits,
            "n_parameterizations": int(ts.features.shape[0]),
            "fit_acceptance": ts.acceptance,
        },
        "software": software_versions(),
        "metrics": {},
    }
    try:
        card["envelope"] = scene_envelope(scene_from_dict(scene))
    except AngvelError as exc:  # a scene whose image beam is not beside the data any more
        raise DatasetError(f"the training set's scene cannot be rebuilt for the model's envelope: {exc}") from exc
    card.update(train_card)
    return card


def write_card(card: dict, model_path: Path) -> Path:
    """Write the card beside ``model_path`` (same name, .json)."""
    p = model_path.with_suffix(".json")
    p.write_text(json.dumps(card, indent=2) + "\n")
    return p
