"""Running an Ω model with onnxruntime only (no torch at run time), and judging its estimates.

A model is an ONNX file (raw features → ``omega``, ``omega_std``, ``R``) with a JSON model card
beside it (same name, ``.json``) that says which feature schema and scene it was trained for,
its training ranges, how its σ_Ω is obtained, its evaluation metrics and the software that
made it. The runtime refuses a model whose schema or scene does not match the data.

Trust (paper Sec. 6.1): an estimate whose predicted R exceeds the scene's critical radius R_c,
whose burst lies outside the training ranges (duration, peak SNR, samples in the burst: the
least and largest value of the training set, the card's ``feature_support``; a card made before
it existed has the 0.1–99.9 % quantiles, ``feature_ranges``), or
whose relative uncertainty σ_Ω/Ω exceeds the model's trust limit (a nearly ambiguous burst,
paper Fig. 6; the limit is in the model card) is flagged, not silently reported. So is an
estimate whose burst's features lie farther from the training features than the card's
threshold (squared Mahalanobis distance beyond a validation-split quantile,
:mod:`angvel.instrument.regress.envelope`), and the scene check reports a run's scene that leaves
the model's envelope (:meth:`OmegaModel.check_scene`).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path

import numpy as np

from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.conditions import ConditionInputs, RowCache
from angvel.instrument.regress.envelope import EnvelopeVerdict, FeatureDensity, check_scene_against_card
from angvel.instrument.regress.errors import ModelError, ModelMismatchError
from angvel.instrument.regress.onnx_graph import FeatureTransform
from angvel.instrument.sim.scene import Scene

FLAG_R_CRITICAL = "R above the critical radius"
FLAG_OMEGA_RANGE = "Ω outside the training range"
FLAG_DURATION = "duration outside the training range"
FLAG_SNR = "peak SNR outside the training range"
FLAG_SAMPLES = "samples outside the training range"
FLAG_AMBIGUOUS = "σ_Ω/Ω above the model's trust limit"
FLAG_UNLIKE = "features unlike the training set"
FLAG_ENVELOPE = "scene outside the model's envelope"
FLAG_RUN = "run unlike the model's scene"

BUNDLED = ("default", "paper-ideal", "paper-mlp", "solid-body", "paper-1ms")


def bundled_model_path(name: str) -> Path:
    """Path of a model shipped in ``models/`` (``default``, ``paper-ideal``, ``paper-mlp`` or
    ``solid-body``, the scene-specific model of the built-in ``solid-body`` scene)."""
    if name not in BUNDLED:
        raise ModelError(f"unknown bundled model {name!r}; bundled: {', '.join(BUNDLED)}")
    return Path(str(resources.files("angvel.models") / f"{name}.onnx"))


@dataclass(frozen=True)
class Estimate:
    """One burst's estimate: omega (rad/s, the magnitude), omega_std (rad/s), R (px), flags."""

    omega: float
    omega_std: float
    R: float
    flags: tuple[str, ...] = field(default_factory=tuple)

    def to_json(self) -> dict:
        return {"omega": self.omega, "omega_std": self.omega_std, "R": self.R, "flags": list(self.flags)}


class OmegaModel:
    """An Ω regressor loaded from ``path`` (.onnx with its .json card).

    Raises ModelError naming the file when it is missing, truncated or corrupt, or when its
    card is missing or malformed.
    """

    def __init__(self, path: str | Path) -> None:
        import onnxruntime as ort

        self.path = Path(path)
        if not self.path.exists():
            raise ModelError(f"model file {str(self.path)!r} does not exist")
        card_path = self.path.with_suffix(".json")
        if not card_path.exists():
            raise ModelError(f"model card {str(card_path)!r} (beside the model) does not exist")
        try:
            self.card = json.loads(card_path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ModelError(f"model card {str(card_path)!r} is not valid JSON: {exc}") from exc
        for key in ("schema", "scene", "head", "training_ranges", "feature_ranges"):
            if key not in self.card:
                raise ModelError(f"model card {str(card_path)!r} lacks the field {key!r}")
        try:
            opts = ort.SessionOptions()
            opts.intra_op_num_threads = 1
            self._session = ort.InferenceSession(str(self.path), opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types for bad files
            raise ModelError(f"model file {str(self.path)!r} is corrupt or truncated: {exc}") from exc
        outs = [o.name for o in self._session.get_outputs()]
        ins = [i.name for i in self._session.get_inputs()]
        if outs != ["omega", "omega_std", "R"] or ins not in (["features"], ["features", "extra"]):
            raise ModelError(f"model file {str(self.path)!r} has inputs {ins} and outputs {outs}, not an angvel Ω model")
        self.n_features = int(self._session.get_inputs()[0].shape[1])
        #: How the model is told a run's stated conditions (None: a model that is not).
        self.conditions: ConditionInputs | None = None
        if ins == ["features", "extra"]:
            try:
                self.conditions = ConditionInputs.from_card(self.card["conditions"])
            except (KeyError, ParameterError) as exc:
                raise ModelError(f"model file {str(self.path)!r} is told a run's conditions, but its card's "
                                 f"'conditions' table is missing or malformed: {exc}") from exc
            width = self._session.get_inputs()[1].shape[1]
            if width != self.conditions.width:
                raise ModelError(f"model file {str(self.path)!r} takes {width} condition inputs, its card "
                                 f"describes {self.conditions.width}")
        inputs = self.conditions
        self._rows = None if inputs is None else RowCache(lambda st: inputs.rows(st, 1))
        self.density: FeatureDensity | None = None
        self._density_transform: FeatureTransform | None = None
        if "feature_density" in self.card:
            try:
                self.density = FeatureDensity.from_card(self.card["feature_density"])
                self._density_transform = FeatureTransform.from_card(self.card["transform"])
            except (KeyError, TypeError, ValueError, ParameterError) as exc:
                raise ModelError(f"model card {str(card_path)!r} has a malformed feature density: {exc}") from exc

    def feature_distance2(self, features: np.ndarray) -> np.ndarray | None:
        """Squared Mahalanobis distance d² of each row of ``features`` (n, F) from the training
        features (in the model's input transform), or None when the card holds no density."""
        if self.density is None or self._density_transform is None:
            return None
        return self.density.distance2(self._density_transform.apply(np.atleast_2d(features)))

    def check_scene(self, scene: Scene) -> EnvelopeVerdict:
        """The envelope verdict of a run's ``scene`` (:mod:`angvel.instrument.regress.envelope`).

        Raises ModelMismatchError naming each fixed part (beam kind, l, p, fit slots, grid, fs)
        that differs from the model's; ranges outside the envelope are returned, not raised.
        """
        return check_scene_against_card(self.card, scene)

    @property
    def name(self) -> str:
        return str(self.card.get("name", self.path.stem))

    @cached_property
    def identity(self) -> dict[str, str]:
        """What every result names the model by: ``{"name": <the card's name>, "sha256": <hex
        SHA-256 of the .onnx file's bytes>}`` (read once; ModelError if the file is gone)."""
        try:
            digest = hashlib.sha256(self.path.read_bytes()).hexdigest()
        except OSError as exc:
            raise ModelError(f"model file {str(self.path)!r} cannot be read to hash it: {exc}") from exc
        return {"name": self.name, "sha256": digest}

    def check_compatible(self, schema_id: str, scene_hash: str, scene_name: str = "") -> None:
        """Refuse data of another feature schema or scene (ModelMismatchError naming the field)."""
        if self.card["schema"] != schema_id:
            raise ModelMismatchError(
                f"model {str(self.path)!r} was trained on feature schema {self.card['schema']!r}, "
                f"the data has {schema_id!r}"
            )
        want = self.card["scene"].get("hash")
        if want != scene_hash:
            raise ModelMismatchError(
                f"model {str(self.path)!r} was trained for scene {self.card['scene'].get('name')!r} "
                f"(hash {str(want)[:12]}…), the data is from scene {scene_name!r} (hash {scene_hash[:12]}…)"
            )

    def condition_row(self, state: dict[str, float] | None) -> np.ndarray | None:
        """The (1, 2K) float32 ``extra`` input of a run that states ``state`` (name → value of
        :data:`~angvel.instrument.regress.conditions.TRANSFORMS`, any subset; None: none),
        or None for a model that is not told conditions. Made once per state. Raises
        ParameterError for an unknown condition or a value with no finite transform."""
        if self._rows is None:
            return None
        return self._rows.row(state or {})

    def predict_rows(self, features: np.ndarray, state: dict[str, float] | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Ω, σ_Ω, R) for each row of ``features`` (n, F) of a run that states ``state`` (its
        per-run conditions, :func:`~angvel.instrument.regress.conditions.declared_conditions`;
        None: nothing; a model not told conditions ignores it). Raises ParameterError for NaN
        rows, a wrong width or a state :meth:`condition_row` refuses."""
        x = np.asarray(features, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.n_features:
            raise ParameterError(f"features must have shape (n, {self.n_features}), got {x.shape}")
        bad = ~np.all(np.isfinite(x), axis=1)
        if bad.any():
            raise ParameterError(f"features with NaN or inf in rows {np.nonzero(bad)[0][:10].tolist()}")
        if x.shape[0] == 0:
            return np.empty(0), np.empty(0), np.empty(0)
        feeds = {"features": x.astype(np.float32)}
        row = self.condition_row(state)
        if row is not None:
            feeds["extra"] = np.repeat(row, x.shape[0], axis=0)
        om, sd, r = self._session.run(None, feeds)
        om = om.astype(np.float64)
        sd = sd.astype(np.float64)
        if self.card["head"] == "mse":
            table = self.card["omega_std_table"]
            sd = np.interp(om, table["omega_pred"], table["omega_std"])
        return om, sd, r.astype(np.float64)

    def estimate(self, feature_sets: list[np.ndarray], n_samples: list[int] | None = None,
                 state: dict[str, float] | None = None) -> list[Estimate]:
        """One estimate per burst from its parameterizations (rows of each array in
        ``feature_sets``): averaged over them if the card says so, else the first. Batched.
        ``state``: the run's stated conditions (:meth:`predict_rows`)."""
        rows = [np.atleast_2d(f) for f in feature_sets]
        if not rows:
            return []
        use = rows if self.card.get("reparam_average", False) else [r[:1] for r in rows]
        om, sd, rr = self.predict_rows(np.concatenate(use), state)
        out = []
        pos = 0
        names = self.card["feature_names"]
        i_dur, i_snr = names.index("duration_10_90"), names.index("peak_snr")
        # what the network was trained on, where the card says (a quantile range would flag a
        # clean bright run's bursts above the 99.9 % quantile of peak SNR though inside it)
        fr = {**self.card["feature_ranges"], **self.card.get("feature_support", {})}
        tr = self.card["training_ranges"]
        rc = float(self.card.get("critical_radius", np.inf))
        trust = float(self.card.get("trust_relative_sigma", np.inf))
        d2 = self.feature_distance2(np.stack([r[0] for r in rows]))
        for k, r in enumerate(use):
            m = r.shape[0]
            o, s, rad = om[pos : pos + m], sd[pos : pos + m], rr[pos : pos + m]
            pos += m
            omega = float(np.exp(np.mean(np.log(np.maximum(o, 1e-9)))))
            std = float(omega * np.mean(s / np.maximum(o, 1e-9)))
            radius = float(np.mean(rad))
            flags = []
            if radius > rc:
                flags.append(FLAG_R_CRITICAL)
            if std > trust * omega:
                flags.append(FLAG_AMBIGUOUS)
            if not tr["omega"][0] <= omega <= tr["omega"][1]:
                flags.append(FLAG_OMEGA_RANGE)
            first = rows[k][0]
            if d2 is not None and self.density is not None and d2[k] > self.density.threshold:
                flags.append(FLAG_UNLIKE)
            if not fr["duration_10_90"][0] <= first[i_dur] <= fr["duration_10_90"][1]:
                flags.append(FLAG_DURATION)
            if not fr["peak_snr"][0] <= first[i_snr] <= fr["peak_snr"][1]:
                flags.append(FLAG_SNR)
            if n_samples is not None and not fr["n_samples"][0] <= n_samples[k] <= fr["n_samples"][1]:
                flags.append(FLAG_SAMPLES)
            out.append(Estimate(omega, std, radius, tuple(flags)))
        return out


def resolve_model(spec: str) -> OmegaModel | None:
    """``none`` → None; ``default`` / ``paper-ideal`` / ``paper-mlp`` → the bundled model; the
    name of a model in the user's model directory (:mod:`angvel.instrument.regress.library`)
    → that model; else a file path."""
    if spec == "none":
        return None
    if spec in BUNDLED:
        return OmegaModel(bundled_model_path(spec))
    from angvel.instrument.regress.library import named_model_path  # it imports this module

    named = named_model_path(spec)
    return OmegaModel(named if named is not None else spec)
