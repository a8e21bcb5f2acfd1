"""Which scenes a model accepts: the envelope rule, and how far a burst's features lie from the
features the model was trained on.

**The envelope rule.** A scene's *fixed parts* — beam kind, l and p (or the fit's Gaussians for a
beam without l), grid, sample rate — must equal the model's: a model for another probe or rate
is refused (:class:`~angvel.instrument.regress.errors.ModelMismatchError`). Everything else is a
*range*: each nuisance's central 99 % (:mod:`angvel.instrument.sim.nuisance`; a parameter that
does not vary is the interval [v, v] of its value), the beam's waist w0 times the waist range,
the training ranges of the orbits. A run's scene is inside the model's envelope when each of
its ranges lies within the model's; a range outside it is reported by name and the run's
estimates are flagged, never refused — the estimates are still computed, but not vouched for.

**Feature distance.** A model's card may hold the mean and a whitening matrix of its training
features (:func:`feature_density`); the squared Mahalanobis distance of a burst's features from
them, d², is compared with a quantile of d² over the validation split, chosen when the model is
trained (never from the data it is judged on). A burst beyond it does not look like any the
model was trained on (a changed noise level, particle or beam), and its estimate is flagged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.errors import ModelMismatchError
from angvel.instrument.sim.nuisance import DIST_KEYS
from angvel.instrument.sim.scene import Scene, scene_from_dict

#: Relative tolerance when comparing ranges (rounding in files).
RANGE_RTOL = 1e-9
#: Quantile of the validation split's d² used as the feature-distance threshold.
OOD_QUANTILE = 0.995


def _nominal(scene: Scene, key: str) -> float:
    det = scene.detector
    return {
        "particle_radius": scene.particle.radius, "noise_std": det.noise_std, "gain": det.gain,
        "offset": det.offset, "waist": 1.0, "imbalance": 1.0, "phase_error": 0.0,
        "ellipticity": 1.0, "pedestal": 0.0, "pixel_snap": float(scene.pixel_snap),
    }[key]


def scene_envelope(scene: Scene) -> dict:
    """The envelope of ``scene`` as a card stores it: ``{"fixed": {...}, "ranges": {key: [lo, hi]}}``.

    Ranges: every nuisance key (gain as the detector's gain times its factor, offset added to
    the detector's offset), ``w0`` for an LG or fringe beam, and the orbit ranges D, R, omega, phi.
    Raises SceneError (via :attr:`Scene.fit_slots`) for a beam that declares no fit slots.
    """
    beam = scene.beam.describe()
    fixed = {
        "beam_kind": beam["kind"],
        "l": abs(int(beam["l"])) if "l" in beam else None,
        "p": int(beam.get("p", 0)) if "l" in beam else None,
        "fit_slots": scene.fit_slots,
        "grid": [scene.grid.width, scene.grid.height],
        "fs": scene.fs,
    }
    drawn = scene.nuisance.envelope()
    ranges: dict[str, list[float]] = {}
    for key in DIST_KEYS:
        v = _nominal(scene, key)
        if key not in drawn:
            ranges[key] = [v, v]
            continue
        lo, hi = drawn[key]
        if key == "gain":
            lo, hi = v * lo, v * hi
        elif key == "offset":
            lo, hi = v + lo, v + hi
        elif key == "pixel_snap":
            # a probability: the run can be snapped (1) or not (0) or both
            lo, hi = (0.0 if lo < 1 else 1.0), (1.0 if hi > 0 else 0.0)
        ranges[key] = [float(lo), float(hi)]
    if "w0" in beam:
        w = float(beam["w0"])
        ranges["w0"] = [w * ranges["waist"][0], w * ranges["waist"][1]]
    t = scene.training
    for key in ("D", "R", "omega", "phi"):
        ranges[key] = [float(x) for x in getattr(t, key)]
    return {"fixed": fixed, "ranges": ranges}


def card_envelope(card: dict) -> dict:
    """The envelope a model card holds, or (older cards) the one of the scene it records."""
    if "envelope" in card:
        return card["envelope"]
    params = card.get("scene", {}).get("parameters")
    if not params:
        raise ModelMismatchError(f"model card {card.get('name')!r} records neither an envelope nor its scene")
    return scene_envelope(scene_from_dict(params))


@dataclass(frozen=True)
class EnvelopeVerdict:
    """How a run's scene compares with a model's envelope.

    fixed: mismatches of fixed parts (each a sentence; non-empty means the model cannot be used);
    outside: ranges of the scene that leave the model's envelope (each a sentence naming the key).
    """

    fixed: tuple[str, ...]
    outside: tuple[str, ...]

    @property
    def inside(self) -> bool:
        """True when the scene is inside the envelope."""
        return not self.fixed and not self.outside


def compare_envelopes(model: dict, scene: dict) -> EnvelopeVerdict:
    """Compare a scene's envelope (from :func:`scene_envelope`) with a model's."""
    fixed = []
    for key, want in model["fixed"].items():
        got = scene["fixed"].get(key)
        if isinstance(want, float) or isinstance(got, float):
            same = got is not None and want is not None and math.isclose(float(got), float(want), rel_tol=RANGE_RTOL)
        else:
            same = got == want
        if not same:
            fixed.append(f"{key} is {got!r}, the model's is {want!r}")
    outside = []
    for key, (lo, hi) in scene["ranges"].items():
        if key not in model["ranges"]:
            continue
        mlo, mhi = model["ranges"][key]
        tol = RANGE_RTOL * max(1.0, abs(mlo), abs(mhi))
        if lo < mlo - tol or hi > mhi + tol:
            outside.append(f"{key} [{lo:.4g}, {hi:.4g}] is not inside the model's [{mlo:.4g}, {mhi:.4g}]")
    return EnvelopeVerdict(tuple(fixed), tuple(outside))


def check_scene_against_card(card: dict, scene: Scene) -> EnvelopeVerdict:
    """The verdict of ``scene`` against the model ``card``; raises ModelMismatchError naming
    each fixed part that differs (a model for another probe, grid or rate)."""
    verdict = compare_envelopes(card_envelope(card), scene_envelope(scene))
    if verdict.fixed:
        raise ModelMismatchError(
            f"model {card.get('name')!r} was trained for another probe or rate than scene {scene.name!r}: "
            + "; ".join(verdict.fixed)
        )
    return verdict


# --- feature distance ----------------------------------------------------------------------

@dataclass(frozen=True)
class FeatureDensity:
    """Mean (F,) and whitening matrix W (F, F) of training features, so that
    d² = |W (x − mean)|² is the squared Mahalanobis distance; threshold: the validation split's
    ``quantile`` of d²."""

    mean: np.ndarray
    whiten: np.ndarray
    threshold: float
    quantile: float

    def distance2(self, features: np.ndarray) -> np.ndarray:
        """d² of each row of ``features`` (n, F)."""
        x = np.atleast_2d(np.asarray(features, dtype=np.float64))
        if x.shape[1] != self.mean.size:
            raise ParameterError(f"features must have {self.mean.size} columns, got {x.shape[1]}")
        z = (x - self.mean) @ self.whiten.T
        return np.einsum("ij,ij->i", z, z)

    def to_card(self) -> dict:
        """The density as a card stores it (plain lists)."""
        return {
            "mean": self.mean.tolist(), "whiten": self.whiten.tolist(),
            "threshold": self.threshold, "quantile": self.quantile,
        }

    @classmethod
    def from_card(cls, d: dict) -> "FeatureDensity":
        """The density from its card entry; raises ParameterError for a malformed one."""
        try:
            mean = np.asarray(d["mean"], dtype=np.float64)
            whiten = np.asarray(d["whiten"], dtype=np.float64)
            threshold, quantile = float(d["threshold"]), float(d["quantile"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ParameterError(f"malformed feature density in the model card: {exc}") from exc
        if whiten.shape != (mean.size, mean.size) or not np.all(np.isfinite(whiten)):
            raise ParameterError(f"feature density: whitening matrix of shape {whiten.shape} for {mean.size} features")
        return cls(mean, whiten, threshold, quantile)


def feature_density(train: np.ndarray, validation: np.ndarray, quantile: float = OOD_QUANTILE,
                    ridge: float = 1e-6) -> FeatureDensity:
    """A :class:`FeatureDensity` fitted on ``train`` (n, F) with its threshold the ``quantile``
    of d² over ``validation`` (m, F). ``ridge`` (relative to each feature's variance) keeps a
    constant or collinear feature from making the covariance singular.

    Raises ParameterError for fewer than F + 2 training rows, an empty validation split or a
    quantile outside (0, 1).
    """
    x = np.asarray(train, dtype=np.float64)
    v = np.asarray(validation, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] < x.shape[1] + 2:
        raise ParameterError(f"need at least F + 2 training rows for a feature density, got shape {x.shape}")
    if v.ndim != 2 or v.shape[0] == 0 or v.shape[1] != x.shape[1]:
        raise ParameterError(f"the validation split must be (m, {x.shape[1]}) with m > 0, got {v.shape}")
    if not 0 < quantile < 1:
        raise ParameterError(f"quantile must be in (0, 1), got {quantile!r}")
    mean = x.mean(axis=0)
    cov = np.cov(x, rowvar=False)
    scale = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    corr = cov / np.outer(scale, scale)
    corr += ridge * np.eye(corr.shape[0])
    chol = np.linalg.cholesky(corr)
    whiten = np.linalg.solve(chol, np.diag(1.0 / scale))  # W = L⁻¹ D⁻¹: |W(x−μ)|² = (x−μ)ᵀ Σ⁻¹ (x−μ)
    dens = FeatureDensity(mean, whiten, math.inf, quantile)
    d2 = dens.distance2(v)
    return FeatureDensity(mean, whiten, float(np.quantile(d2, quantile)), quantile)
