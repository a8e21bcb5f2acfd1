"""A model for another sample rate by the time-scale similarity of a transit (paper Sec. 2:
the Ω range scales with the sample rate).

A transit at Ω sampled at fs is, sample for sample, the transit at s·Ω sampled at s·fs: the
particle turns Ω/fs rad per sample in both, so the samples, their noise and the fit in samples
are the same (:meth:`angvel.instrument.sim.scene.Scene.time_scaled`; on the paper scene the
two streams agree to 1e-11 of the peak, tests/test_timescale.py). Every feature in seconds is
then 1/s of its value at fs, a feature in ln s is ln s lower, the others (r², amplitudes,
shape, peak SNR, counts) are equal, and the right answer is s·Ω. So the model of the scene at
s·fs is the model of the scene at fs with

    x_src = T(x) (times × s, ln-times + ln s),   Ω = s·Ω_src(x_src),   σ_Ω = s·σ_src,   R = R_src,

and this is exact, not a fit: nothing is trained. :func:`time_scaled_model` writes it as an
ordinary angvel ONNX model — the input standardization's constants changed (for a log-scaled time
input log(x + ε): ε ÷ s and its mean − ln s; for a linear one its mean and std ÷ s; for ln s, its
mean − ln s) and one multiplication by s after the Gaussian head's Ω (σ_Ω is made from Ω, so it
follows) — and checks the result against the source model before writing. The card's transform, feature ranges, Ω ranges
and scene follow, its training set is the source's (its seeds draw the same transits of the new
scene); its metrics are not copied (they are the source's, on the source scene): run
``angvel evaluate --model NEW --scene SCENE --update-card`` on the new scene's own held-out
transits. Building needs the ``onnx`` package (``train`` extra); the model runs on onnxruntime
as any other.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.errors import ModelError, ModelMismatchError
from angvel.instrument.sim.scene import Scene, scene_from_dict
from angvel.instrument.signal.features import FeatureSchema

#: The check before writing compares s·Ω_src(T(x)) with the new model's Ω(x) (and σ_Ω, R) on
#: the same vectors. The changed constants round differently in float32, which moves the
#: network's inputs in their 7th digit; the source's outputs are themselves that sensitive (its
#: Gaussian head forms the ensemble's variance of ln Ω as E[ln Ω²] − E[ln Ω]² in float32, so σ_Ω
#: moves in its 3rd digit). So each output may differ by CHECK_FACTOR × the largest change the
#: source shows when every input is multiplied by 1 + CHECK_NUDGE, plus CHECK_FLOOR.
CHECK_NUDGE = 1e-7
CHECK_FACTOR = 2.0
CHECK_FLOOR = 1e-6


def time_kinds(schema: FeatureSchema) -> list[str]:
    """Per feature of ``schema``: ``"s"`` (a time in s), ``"ln s"`` (ln of a time in s) or ``""``
    (dimensionless), from the schema's units."""
    out = []
    for _, unit in schema.fields:
        if unit == "ln s":
            out.append("ln s")
        elif unit == "s" or unit.startswith("s "):
            out.append("s")
        else:
            out.append("")
    return out


def source_features(features: np.ndarray, kinds: list[str], factor: float) -> np.ndarray:
    """T(x): features (n, F) of bursts at factor·fs as the source model sees them (times ×
    factor, ln-times + ln factor); with 1/factor, the other way."""
    x = np.array(features, dtype=np.float64, copy=True)
    for j, kind in enumerate(kinds):
        if kind == "s":
            x[:, j] *= factor
        elif kind == "ln s":
            x[:, j] += math.log(factor)
    return x


def _scaled_transform(tr: dict, kinds: list[str], factor: float) -> dict:
    """The card's input transform for features at factor·fs that gives the source's z."""
    log_mask = list(tr["log_mask"])
    eps, mean, std = list(map(float, tr["eps"])), list(map(float, tr["mean"])), list(map(float, tr["std"]))
    ln_f = math.log(factor)
    for j, kind in enumerate(kinds):
        if kind == "s" and log_mask[j]:
            eps[j] /= factor
            mean[j] -= ln_f
        elif kind == "s":
            mean[j] /= factor
            std[j] /= factor
        elif kind == "ln s":
            if log_mask[j]:
                raise ParameterError(f"feature {j} (ln s) is log-scaled in the model's transform: no exact rescaling")
            mean[j] -= ln_f
    return {**tr, "eps": eps, "mean": mean, "std": std}


def _source_scene(card: dict) -> Scene:
    try:
        return scene_from_dict(copy.deepcopy(card["scene"]["parameters"]))
    except (KeyError, TypeError) as exc:
        raise ModelError(f"model card of {card.get('name')!r} holds no scene parameters: {exc}") from exc


def time_scaled_model(model_path: str | Path, scene: Scene, out: str | Path, *, name: str | None = None,
                      command: str = "") -> Path:
    """Write the model of ``scene`` derived from the model at ``model_path`` (its .onnx with the
    card beside it) by the time-scale similarity (module docstring), to ``out`` (.onnx, card
    beside it). The factor s is scene.fs / the source scene's fs; ``scene`` must be the source
    scene time-scaled by s (:meth:`Scene.time_scaled`: same content hash).

    Returns the path written. Raises ModelError for a source without the needed card fields or
    the ``onnx`` package missing, ModelMismatchError when ``scene`` is not the source's scene
    time-scaled, ParameterError for a head or transform that has no exact rescaling or an
    ``out`` that exists, and ModelError if the written graph fails its check against the source.
    """
    from angvel.instrument.regress.runtime import OmegaModel

    try:
        import onnx
        from onnx import numpy_helper
    except ImportError as exc:  # pragma: no cover - the train extra has it
        raise ModelError("time-scaling a model needs the onnx package: pip install 'angvel[train]'") from exc
    src_path = Path(model_path)
    src = OmegaModel(src_path)
    card = src.card
    out = Path(out)
    if out.suffix != ".onnx":
        raise ParameterError(f"out must be a .onnx file, got {str(out)!r}")
    if out.exists() or out.with_suffix(".json").exists():
        raise ParameterError(f"{str(out)!r} (or its card) exists: choose another path")
    if card.get("head") != "gaussian":
        raise ParameterError(f"model {src.name!r} has head {card.get('head')!r}: only the 'gaussian' head "
                             "(ln Ω out of the network) is rescaled exactly by a constant")
    source_scene = _source_scene(card)
    factor = scene.fs / source_scene.fs
    try:
        twin = source_scene.time_scaled(factor)
    except Exception as exc:  # SceneError: a scene with nuisances has no exact twin
        raise ModelMismatchError(f"model {src.name!r}'s scene {source_scene.name!r} cannot be time-scaled: {exc}") from exc
    if twin.content_hash() != scene.content_hash():
        raise ModelMismatchError(
            f"scene {scene.name!r} is not model {src.name!r}'s scene {source_scene.name!r} time-scaled by "
            f"{factor:g} (fs {source_scene.fs:g} → {scene.fs:g} Hz; Ω, arrival rate and low-pass × {factor:g}, "
            "everything else equal)")
    schema = FeatureSchema.from_id(card["schema"])
    kinds = time_kinds(schema)
    if schema.names != card["feature_names"]:
        raise ModelError(f"model {src.name!r}: its card's feature names are not schema {schema.id}'s")

    model = onnx.load(str(src_path))
    inits = {t.name: t for t in model.graph.initializer}
    new_tr = _scaled_transform(card["transform"], kinds, factor)

    def put(name: str, value: np.ndarray) -> None:
        if name not in inits:
            raise ModelError(f"model {src.name!r}'s graph has no constant {name!r}: not an angvel graph")
        inits[name].CopyFrom(numpy_helper.from_array(np.asarray(value, dtype=np.float32), name))

    put("eps", np.asarray(new_tr["eps"]))
    put("mean", np.asarray(new_tr["mean"]))
    put("inv_std", 1.0 / np.asarray(new_tr["std"]))
    # Ω = s·exp(mean ln Ω): a Mul after the head's Exp. (Adding ln s to the ln Ω biases instead
    # would change the float32 rounding of the ensemble variance, E[ln Ω²] − E[ln Ω]², by 1e-3.)
    nodes = list(model.graph.node)
    at = [k for k, n in enumerate(nodes) if list(n.output) == ["omega"]]
    if len(at) != 1 or nodes[at[0]].op_type != "Exp":
        raise ModelError(f"model {src.name!r}'s graph does not end its Ω in one Exp: not an angvel Gaussian head")
    nodes[at[0]].output[0] = "omega_source"
    model.graph.initializer.append(numpy_helper.from_array(np.asarray(factor, dtype=np.float32), "time_scale"))
    mul = onnx.helper.make_node("Mul", ["omega_source", "time_scale"], ["omega"], name="time_scale_omega")
    del model.graph.node[:]
    model.graph.node.extend(nodes[: at[0] + 1] + [mul] + nodes[at[0] + 1:])

    new_card = copy.deepcopy(card)
    new_card["name"] = name or out.stem
    new_card["created"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
    new_card["command"] = command
    new_card["scene"] = {"name": scene.name, "hash": scene.content_hash(), "parameters": scene.to_dict()}
    new_card["transform"] = new_tr
    tr = new_card["training_ranges"]
    tr["omega"] = [tr["omega"][0] * factor, tr["omega"][1] * factor]
    for key, rng in list(new_card["feature_ranges"].items()):
        if key in schema.names and kinds[schema.names.index(key)] == "s":
            new_card["feature_ranges"][key] = [rng[0] / factor, rng[1] / factor]
        elif key in schema.names and kinds[schema.names.index(key)] == "ln s":
            new_card["feature_ranges"][key] = [rng[0] - math.log(factor), rng[1] - math.log(factor)]
    if "omega_scale" in new_card:
        new_card["omega_scale"] = float(new_card["omega_scale"]) * factor
    sha = hashlib.sha256(src_path.read_bytes()).hexdigest()
    new_card["derived_from"] = {
        "name": src.name, "sha256": sha, "time_scale": factor, "scene": card["scene"].get("name"),
        "how": "time-scale similarity (instrument/regress/timescale.py): times in s ÷ s, ln-times − ln s, "
               "Ω and σ_Ω × s; the network's weights are the source's",
        "dataset": "the source's training set (card 'dataset': its preset, parameterizations and seeds, made on "
                   "the source scene; by the similarity its seeds draw the same transits of this scene, so they "
                   "are not held-out seeds here either)",
    }
    for key in ("metrics", "panels", "feature_density_source", "renamed_from", "build"):
        new_card.pop(key, None)
    from angvel.instrument.regress.card import software_versions

    new_card["software"] = software_versions()

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".part")
    onnx.save(model, str(tmp))
    tmp_card = tmp.with_suffix(".json")
    tmp_card.write_text(json.dumps(new_card, indent=1))
    try:
        _check_against_source(src, tmp, kinds, factor)
    except Exception:
        tmp.unlink(missing_ok=True)
        tmp_card.unlink(missing_ok=True)
        raise
    tmp.replace(out)
    tmp_card.replace(out.with_suffix(".json"))
    return out


def _check_against_source(src: Any, new_path: Path, kinds: list[str], factor: float) -> None:
    """The new graph against the source on 256 feature vectors spread over the source's input
    range (drawn in its standardized space): Ω(x) = s·Ω_src(T(x)), σ_Ω likewise, R equal (to
    the source's own float32 rounding: CHECK_NUDGE), and the same feature distance d². Raises
    ModelError naming the output that differs."""
    import onnxruntime as ort

    from angvel.instrument.regress.onnx_graph import FeatureTransform
    from angvel.instrument.regress.runtime import OmegaModel

    t = FeatureTransform.from_card(src.card["transform"])
    z = np.random.default_rng(0).normal(0.0, 1.0, (256, t.mean.size))
    y = t.mean + z * t.std
    x_src = np.where(t.log_mask, np.exp(y) - t.eps, y)
    x_src = np.where(t.log_mask, np.maximum(x_src, 0.0), x_src)
    x_new = source_features(x_src, kinds, 1.0 / factor)  # the same bursts at factor·fs
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    new = ort.InferenceSession(str(new_path), opts, providers=["CPUExecutionProvider"])
    om_n, sd_n, r_n = (v.astype(np.float64) for v in new.run(None, {"features": x_new.astype(np.float32)}))
    om_s, sd_s, r_s = src.predict_rows(x_src)
    nudged = src.predict_rows(x_src * (1.0 + CHECK_NUDGE))

    def rel(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-9)))

    for label, a, b, b_src, b_nudged in (("Ω", om_n, factor * om_s, om_s, nudged[0]),
                                         ("σ_Ω", sd_n, factor * sd_s, sd_s, nudged[1]),
                                         ("R", r_n, r_s, r_s, nudged[2])):
        allowed = CHECK_FACTOR * rel(b_nudged, b_src) + CHECK_FLOOR
        if not rel(a, b) <= allowed:
            raise ModelError(f"the time-scaled graph's {label} differs from the source's by {rel(a, b):.1e} "
                             f"(relative; the source's own float32 rounding allows {allowed:.1e})")
    tmp = OmegaModel(new_path)
    d_new, d_src = tmp.feature_distance2(x_new), src.feature_distance2(x_src)
    if d_new is not None and d_src is not None and not np.allclose(d_new, d_src, rtol=1e-6, atol=1e-6):
        raise ModelError("the time-scaled card's feature distance differs from the source's")
