"""The per-run conditions a run states, as inputs a network can be told.

A real run is one draw of its scene's per-run nuisances (paper-lab: noise σ, gain, offset,
waist, petal imbalance, relative phase error, ellipticity, pedestal, pixel snapping). A lab
measures most of them before it records — the noise σ and the offset from the detector's dark
baseline, the gain from its settings, the beam's waist, balance, ellipticity and pedestal from a
camera image of the probe (``angvel scene from-image``) — and says so in the run's scene by
giving a single value instead of a distribution. A network trained over the mixture of all runs
that is not told them must cover every run with one σ_Ω; told them, it needs to cover only the
run it is looking at (issue 11: the model of paper-lab read a nominal run's bursts with ±σ_Ω
covering 83 % instead of 68 %).

Each condition (:data:`TRANSFORMS`) enters a network as two inputs, (its standardized transform
× known, known): a condition the scene does not fix is (0, 0). In training every transit's own
conditions are told in one of three ways (:func:`training_masks`): all, none, or each with
probability ½, so that one network reads a run that states its whole beam, one that states
nothing, and one that states part of it. :class:`ConditionInputs` holds the standardization (fitted
on the training transits) and makes the rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from angvel.instrument.errors import ParameterError

#: How each condition of the truth table enters a network: ln for the factors and the tracer
#: radius, the value for the rest. Units as in the truth table: noise_std and offset V,
#: phase_error rad, particle_radius px, the others dimensionless; pixel_snap 0 or 1.
TRANSFORMS = {"noise_std": "ln", "gain": "ln", "offset": "value", "waist": "value", "imbalance": "ln",
              "phase_error": "value", "ellipticity": "value", "pedestal": "value", "pixel_snap": "value",
              "particle_radius": "ln"}
#: The per-run conditions (what one run of a scene draws once; the radius probe is told these).
RUN_CONDITION_NAMES = ("noise_std", "gain", "offset", "waist", "imbalance", "phase_error", "ellipticity",
                       "pedestal", "pixel_snap")
#: What the Ω model is told: the per-run conditions and the tracer radius — the latter only
#: where the run's scene says its tracers are all of one size (no radius distribution), as the
#: paper's scene does; a scene of polydisperse tracers states no radius.
OMEGA_CONDITION_NAMES = (*RUN_CONDITION_NAMES, "particle_radius")
#: How a training transit's conditions are told, with these probabilities: all, none, each
#: with probability ½.
MASK_MIXTURE = (1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0)


def transformed(values: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """(n, K) condition values of ``names`` → their transforms (:data:`TRANSFORMS`; a copy).
    A factor ≤ 0 gives −inf or NaN: the caller checks."""
    v = np.array(values, dtype=np.float64, copy=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        for k, name in enumerate(names):
            if TRANSFORMS[name] == "ln":
                v[:, k] = np.log(v[:, k])
    return v


def declared_conditions(scene: Any) -> dict[str, float]:
    """The conditions a run of ``scene`` (a :class:`~angvel.instrument.sim.scene.Scene`)
    states: name → value of each of :data:`OMEGA_CONDITION_NAMES` the scene fixes (no
    distribution, or one of a single value; pixel snap 0 or 1; the tracer radius when the
    tracers are all of one size), as the simulator runs it
    (:meth:`~angvel.instrument.sim.nuisance.ConditionDrawer.draw_run`: a fixed gain or offset is
    the scene's nominal value times or plus it). A condition it draws is absent; a noiseless
    scene states no noise (ln 0 is no input)."""
    from angvel.instrument.sim.nuisance import ConditionDrawer, NominalValues

    n = scene.nuisance
    drawn = {k for k in RUN_CONDITION_NAMES if k != "pixel_snap" and getattr(n, k) is not None
             and not getattr(n, k).is_fixed}
    if n.pixel_snap is not None:
        lo, hi = n.pixel_snap.envelope()
        if not (lo == hi and lo in (0.0, 1.0)):  # a snap probability: each run is drawn
            drawn.add("pixel_snap")
    # what is not drawn is a single value: the simulator's own draw of it is that value (the
    # generator only picks what is drawn, and an ellipse's angle, which no network is told)
    drawer = ConditionDrawer(n, NominalValues.of_scene(scene))
    rng = np.random.default_rng(0)
    run = drawer.draw_run(rng)
    out = {k: float(run[k]) for k in RUN_CONDITION_NAMES if k not in drawn}
    if n.particle_radius is None or n.particle_radius.is_fixed:
        out["particle_radius"] = float(drawer.draw_transit(rng, run).particle_radius)
    if out.get("noise_std", 1.0) <= 0:
        del out["noise_std"]
    return out


def training_masks(n: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """(n, k) float 0/1 masks of which of k conditions each of ``n`` training rows is told,
    drawn from :data:`MASK_MIXTURE` with ``rng``."""
    case = rng.choice(3, size=n, p=MASK_MIXTURE)
    partial = (rng.random((n, k)) < 0.5).astype(np.float64)
    return np.where((case == 0)[:, None], 1.0, np.where((case == 1)[:, None], 0.0, partial))


@dataclass(frozen=True)
class ConditionInputs:
    """The conditions a network is told, ``names`` (of :data:`TRANSFORMS`), and the
    standardization of their transforms: ``mean`` and ``std`` (K,), fitted on a training set's
    transits. Raises ParameterError for an unknown name, shapes other than (K,) or a std ≤ 0."""

    names: tuple[str, ...]
    mean: np.ndarray
    std: np.ndarray

    def __post_init__(self) -> None:
        unknown = [c for c in self.names if c not in TRANSFORMS]
        if unknown or not self.names:
            raise ParameterError(f"unknown run conditions {unknown or list(self.names)}; known: {list(TRANSFORMS)}")
        k = len(self.names)
        if np.shape(self.mean) != (k,) or np.shape(self.std) != (k,) or not np.all(np.asarray(self.std) > 0):
            raise ParameterError(f"condition inputs need {k} means and {k} positive scales, got "
                                 f"{np.shape(self.mean)} and {np.shape(self.std)}")

    @classmethod
    def fit(cls, names: tuple[str, ...], values: np.ndarray) -> "ConditionInputs":
        """From (n, K) raw values of ``names`` of training transits (a condition the set does
        not vary gets scale 1). Raises ParameterError for a transform that is not finite."""
        v = transformed(values, names)
        if not np.all(np.isfinite(v)):
            raise ParameterError("training conditions with no finite transform (a factor or radius ≤ 0?)")
        std = v.std(axis=0)
        return cls(tuple(names), v.mean(axis=0), np.where(std > 1e-12, std, 1.0))

    @classmethod
    def from_card(cls, table: dict) -> "ConditionInputs":
        """From a card's table (``names``, ``mean``, ``std``); raises ParameterError for a
        malformed table, an unknown condition or a transform other than this version's."""
        try:
            names = tuple(table["names"])
            mean = np.asarray(table["mean"], dtype=np.float64)
            std = np.asarray(table["std"], dtype=np.float64)
            hows = list(table.get("transforms", [TRANSFORMS.get(c) for c in names]))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ParameterError(f"malformed condition inputs table: {exc!r}") from exc
        if hows != [TRANSFORMS.get(c) for c in names]:
            raise ParameterError(f"condition transforms {hows} of {list(names)} are not this version's")
        return cls(names, mean, std)

    def to_card(self) -> dict:
        """The card's table: names, transforms, mean and std."""
        return {"names": list(self.names), "transforms": [TRANSFORMS[c] for c in self.names],
                "mean": np.asarray(self.mean).tolist(), "std": np.asarray(self.std).tolist()}

    @property
    def width(self) -> int:
        """Number of network inputs: two per condition."""
        return 2 * len(self.names)

    def standardized(self, values: np.ndarray) -> np.ndarray:
        """(n, K) raw values of :attr:`names` → standardized transforms."""
        return (transformed(values, self.names) - self.mean) / self.std

    def rows(self, state: dict[str, float] | None, n: int) -> np.ndarray:
        """The (n, 2K) inputs of ``n`` bursts of a run that states ``state`` (name → value of
        any conditions of :data:`TRANSFORMS`; those not among :attr:`names` are not this
        network's inputs and are left out; None or {}: nothing told). Raises ParameterError for
        an unknown name or a value with no finite transform."""
        state = state or {}
        unknown = sorted(set(state) - set(TRANSFORMS))
        if unknown:
            raise ParameterError(f"unknown run conditions {unknown}; known: {list(TRANSFORMS)}")
        values = np.array([[float(state.get(c, 1.0 if TRANSFORMS[c] == "ln" else 0.0)) for c in self.names]])
        known = np.array([1.0 if c in state else 0.0 for c in self.names])
        z = self.standardized(values)[0]
        if not np.all(np.isfinite(z[known > 0])):
            bad = {c: state[c] for c, ok in zip(self.names, np.isfinite(z)) if c in state and not ok}
            raise ParameterError(f"run conditions {bad} have no finite transform (a factor or radius of 0?)")
        row = np.concatenate([np.where(known > 0, z, 0.0), known])
        return np.repeat(row[None, :], n, axis=0)

    def masked(self, values: np.ndarray, known: np.ndarray) -> np.ndarray:
        """Training inputs: (n, K) raw values told as ``known`` (n, K) 0/1 says → (n, 2K)."""
        return np.hstack([self.standardized(values) * known, known])


class RowCache:
    """The float32 (1, 2K) condition row of each run state, made once by ``build(state)``: a
    run reads thousands of bursts with one state. Holds at most ``limit`` states (beyond them
    a row is made on each call, never kept)."""

    def __init__(self, build: Callable[[dict[str, float] | None], np.ndarray], limit: int = 64) -> None:
        self._build = build
        self._limit = int(limit)
        self._rows: dict = {}

    def row(self, state: dict[str, float] | None) -> np.ndarray:
        """The row of ``state`` (None and {} are distinct keys, as the builder may treat them
        so); whatever ``build`` raises, raised."""
        key = None if state is None else tuple(sorted(state.items()))
        row = self._rows.get(key)
        if row is None:
            row = np.asarray(self._build(state), dtype=np.float32)
            if len(self._rows) < self._limit:
                self._rows[key] = row
        return row
