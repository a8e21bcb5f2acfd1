"""Choosing the Ω regressor for the live path, and adapting an :class:`OmegaModel` to the
live predictor contract (:class:`~angvel.instrument.acquire.results.OmegaPredictor`).

A model is named ``none`` (no predictor: results stop after the fit), ``default``,
``paper-ideal`` or ``paper-mlp`` (bundled in ``models/``), or given as the path of an ``.onnx`` file with its
JSON card beside it. :func:`load_predictor` is the one place that resolves a name, so the rig
validation, ``measure --model``, the daemon and the GUI all follow.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from angvel.instrument.acquire.results import flag_bits
from angvel.instrument.regress.runcheck import FlowShape, ModelExpectation, RunCheck
from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.envelope import EnvelopeVerdict
from angvel.instrument.regress.conditions import declared_conditions
from angvel.instrument.regress.library import named_model_path, user_model_dir
from angvel.instrument.regress.runtime import FLAG_ENVELOPE, BUNDLED, OmegaModel, resolve_model
from angvel.instrument.sim.scene import Scene

log = logging.getLogger(__name__)

#: Model names the live path accepts besides a path to an .onnx file.
MODEL_NAMES: tuple[str, ...] = ("none", *BUNDLED)


def check_model_spec(spec: str, base_dir: Path | None = None) -> str:
    """``spec`` if it names a model (a name of :data:`MODEL_NAMES` or an existing .onnx file,
    relative paths resolved against ``base_dir``); the resolved spec is returned. Raises
    ParameterError naming the spec and the choices."""
    if spec in MODEL_NAMES or named_model_path(spec) is not None:
        return spec
    p = Path(spec)
    if base_dir is not None and not p.is_absolute():
        p = base_dir / p
    if p.suffix == ".onnx" and p.exists():
        return str(p)
    raise ParameterError(
        f"unknown model {spec!r}; available: {', '.join(MODEL_NAMES)}, a model of the user model directory "
        f"({user_model_dir()}; angvel model list), or the path of an existing .onnx model"
    )


def card_trained_preset(card: dict) -> str | None:
    """The fitter preset of the training set a model card describes (None if it does not say)."""
    preset = card.get("dataset", {}).get("spec", {}).get("preset")
    return str(preset) if preset else None


def model_card_of(spec: str) -> dict | None:
    """The card of model ``spec`` (as :func:`check_model_spec` returns it), read without
    loading the model; None for ``none``, or when the card is missing or unreadable (loading
    the model then reports what is wrong)."""
    if spec == "none":
        return None
    path = named_model_path(spec) or Path(spec)
    try:
        card = json.loads(path.with_suffix(".json").read_text())
    except (OSError, ValueError):
        return None
    return card if isinstance(card, dict) else None


def trained_preset_of(spec: str) -> str | None:
    """The fitter preset model ``spec`` (as :func:`check_model_spec` returns it) was trained
    on, read from its card without loading the model — so a command or the GUI can pick the
    preset that goes with a model. None for ``none``, or when the card is missing, unreadable
    or does not say."""
    card = model_card_of(spec)
    return card_trained_preset(card) if card is not None else None


class ModelPredictor:
    """An :class:`~angvel.instrument.regress.runtime.OmegaModel` behind the live predictor contract.

    ``schema_id`` is the model's feature schema, so the live path computes the features the
    model was trained on; :meth:`check_scene` refuses a scene the model was not trained for.
    Estimates follow :meth:`OmegaModel.estimate` (averaged over a burst's parameterizations
    when the model's card says so); its flags become integer bits (:data:`FLAG_BITS`).
    """

    def __init__(self, model: OmegaModel) -> None:
        self.model = model
        self.schema_id: str = str(model.card["schema"])
        self._scene_flags = 0  # bits every estimate carries (the run's scene outside the envelope)
        self._scene: Scene | None = None  # the run's declared scene (None: the model's own)
        self._state: dict[str, float] | None = None  # the conditions it states (model told them)
        #: The run-level check of this run (:mod:`angvel.instrument.regress.runcheck`); the
        #: live worker feeds it every estimated burst and flags the rest of a run it warns about.
        self.run_check = RunCheck(ModelExpectation.from_card(model.card))

    @property
    def name(self) -> str:
        """The model's name (from its card)."""
        return self.model.name

    @property
    def identity(self) -> dict[str, str]:
        """The model's name and the SHA-256 of its .onnx file (:attr:`OmegaModel.identity`)."""
        return self.model.identity

    @property
    def stated_conditions(self) -> dict[str, float] | None:
        """The run conditions (name → value) the model is told — what the run's declared scene
        fixes (:meth:`check_scene`) — or None for a model that is not told conditions."""
        if self.model.conditions is None:
            return None
        return dict(self._state) if self._state is not None else {}

    @property
    def trained_preset(self) -> str | None:
        """The fitter preset of the model's training set (None if the card does not say)."""
        return card_trained_preset(self.model.card)

    def check_scene(self, scene_hash: str, scene_name: str, scene: Scene | None = None) -> EnvelopeVerdict | None:
        """Check the run's scene against the model.

        With the ``scene`` itself (at the DAQ's sample rate) the envelope rule applies
        (:mod:`angvel.instrument.regress.envelope`): ModelMismatchError when its fixed parts
        (probe, grid, rate) differ; when it leaves the model's envelope, every later estimate
        is flagged ``scene outside the model's envelope`` and the verdict says why; a model told
        a run's conditions is told from then on what the scene fixes
        (:func:`~angvel.instrument.regress.conditions.declared_conditions`). With only
        its content hash (an older recording), the hash must be the model's scene's.
        """
        if scene is None:
            self.model.check_compatible(self.schema_id, scene_hash, scene_name)
            return None
        verdict = self.model.check_scene(scene)
        self._scene = scene
        self._state = declared_conditions(scene) if self.model.conditions is not None else None
        self.run_check = RunCheck(ModelExpectation.from_card(self.model.card, scene))  # a new run
        self._scene_flags = 0 if verdict.inside else flag_bits([FLAG_ENVELOPE])
        if not verdict.inside:
            log.warning("model %s: the run's scene %r is outside the model's envelope (%s): every estimate is flagged",
                        self.name, scene_name, "; ".join(verdict.outside))
        return verdict

    def expect_flow(self, rate: float, n: int, kind: str, shape: FlowShape | None = None) -> None:
        """From now on the run check expects ``rate`` of estimates less certain than the trust
        limit — a simulated ``kind`` flow's (``n`` estimates; :meth:`ModelExpectation.for_flow`)
        — instead of the model's own scene's, and, with ``shape``, bursts shaped as the
        simulated flow's. Call after :meth:`check_scene` (which starts a new run). Raises
        ParameterError for a rate outside [0, 1] or n < 1."""
        self.run_check = RunCheck(ModelExpectation.from_card(self.model.card, self._scene).for_flow(rate, n, kind, shape))

    def predict(
        self,
        features: np.ndarray,
        *,
        n_samples: np.ndarray | None = None,
        reparam: Sequence[tuple[np.ndarray, ...]] | None = None,
    ) -> dict[str, np.ndarray]:
        """Ω (rad/s), σ_Ω (rad/s), R (px) and integer flags for each row of ``features``."""
        x = np.atleast_2d(np.asarray(features, dtype=np.float64))
        extra = reparam if reparam is not None else [()] * x.shape[0]
        sets = [np.vstack([row, *more]) if len(more) else row[None, :] for row, more in zip(x, extra)]
        counts = None if n_samples is None else [int(n) for n in n_samples]
        est = self.model.estimate(sets, counts, state=self._state)
        return {
            "omega": np.array([e.omega for e in est], dtype=np.float64),
            "omega_std": np.array([e.omega_std for e in est], dtype=np.float64),
            "R": np.array([e.R for e in est], dtype=np.float64),
            "flags": np.array([flag_bits(e.flags) | self._scene_flags for e in est], dtype=np.int64),
        }


def load_predictor(spec: str) -> ModelPredictor | None:
    """The predictor for model ``spec`` (see :func:`check_model_spec`); None for ``"none"``.
    Raises ParameterError for an unknown name, ModelError for a missing or corrupt file."""
    model = resolve_model(check_model_spec(spec))
    return None if model is None else ModelPredictor(model)
