"""What the live path publishes: one :class:`LiveResult` per detected burst, plus
:class:`LostSamples` notices; and the optional Ω predictor's contract.

A result always carries its burst's run sample indices (``start``/``stop`` with tails,
``core_start``/``core_stop``), so every estimate can be traced back to the raw samples of the
recording. Its ``status`` is one of:

- ``accepted``: the fit passed and features exist (and, with a model, Ω was estimated);
- ``rejected``: the detector or the fitter refused the burst; ``reason`` says why;
- ``skipped``: the burst was not fitted — ``skipped: overload`` when the fit queue was full,
  ``skipped: stopped`` when the run stopped before its fit finished. The raw samples are in
  the recording and can be re-analyzed offline (:func:`angvel.instrument.acquire.recording.analyze_recording`).

Live fits go through :func:`fit_task`, offline ones through
:mod:`angvel.instrument.signal.batch`; both make the same
:func:`~angvel.instrument.signal.analysis.analyze_burst` call per burst, so the two give
identical results.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from enum import StrEnum
from typing import Protocol

import numpy as np

from angvel.instrument.acquire.errors import AcquireError
from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.runtime import (
    FLAG_AMBIGUOUS,
    FLAG_DURATION,
    FLAG_ENVELOPE,
    FLAG_OMEGA_RANGE,
    FLAG_R_CRITICAL,
    FLAG_RUN,
    FLAG_SAMPLES,
    FLAG_SNR,
    FLAG_UNLIKE,
)
from angvel.instrument.signal.analysis import BurstResult, analyze_burst
from angvel.instrument.signal.detector import Burst
from angvel.instrument.signal.features import FeatureSchema
from angvel.instrument.signal.presets import FitPreset

REASON_OVERLOAD = "skipped: overload"
REASON_STOPPED = "skipped: stopped"
#: ``flags`` bit set by the live path when the predictor failed on a batch (no Ω then).
FLAG_PREDICTOR_ERROR = 1 << 30
#: The bit of each estimate flag (paper Sec. 6.1 trust rules, :mod:`angvel.instrument.regress.runtime`).
FLAG_BITS: Mapping[str, int] = {
    FLAG_R_CRITICAL: 1 << 0,
    FLAG_OMEGA_RANGE: 1 << 1,
    FLAG_DURATION: 1 << 2,
    FLAG_SNR: 1 << 3,
    FLAG_SAMPLES: 1 << 4,
    FLAG_AMBIGUOUS: 1 << 5,
    FLAG_UNLIKE: 1 << 6,
    FLAG_ENVELOPE: 1 << 7,
    FLAG_RUN: 1 << 8,
    "predictor error": FLAG_PREDICTOR_ERROR,
}


def flag_bits(names: Sequence[str]) -> int:
    """The integer flags for estimate flag ``names``; raises ParameterError for an unknown name."""
    bits = 0
    for n in names:
        if n not in FLAG_BITS:
            raise ParameterError(f"unknown estimate flag {n!r}; known: {', '.join(FLAG_BITS)}")
        bits |= FLAG_BITS[n]
    return bits


def flag_names(bits: int) -> list[str]:
    """The names of the estimate flags set in ``bits`` (unknown bits as ``bit N``)."""
    names = [n for n, b in FLAG_BITS.items() if bits & b]
    rest = int(bits) & ~sum(FLAG_BITS.values())
    names += [f"bit {k}" for k in range(64) if rest >> k & 1]
    return names

#: Keys a predictor must return, each an array of shape (n,).
PREDICTION_KEYS = ("omega", "omega_std", "R", "flags")


class ResultStatus(StrEnum):
    """The verdict on one burst (see the module docstring)."""

    ACCEPTED = "accepted"
    REJECTED = "rejected"
    SKIPPED = "skipped"


class OmegaPredictor(Protocol):
    """The regressor's contract: ``predict(features, n_samples=..., reparam=...)`` with
    ``features`` of shape (n, F) (one burst per row), ``n_samples`` the bursts' core lengths
    (samples, shape (n,)) and ``reparam`` the feature vectors of each burst's further
    parameterizations (a sequence of n tuples, possibly empty) returns arrays of shape (n,)
    under the keys ``omega`` (rad/s), ``omega_std`` (rad/s), ``R`` (px) and ``flags``
    (integer bit flags, see :data:`FLAG_BITS`). A predictor may declare the feature schema
    it needs as an attribute ``schema_id`` (e.g. ``"angvel.features.v2/8"``); the live path
    then computes that schema (default: ``angvel.features.v1``)."""

    def predict(
        self,
        features: np.ndarray,
        *,
        n_samples: np.ndarray | None = None,
        reparam: Sequence[tuple[np.ndarray, ...]] | None = None,
    ) -> Mapping[str, np.ndarray]:
        """Estimates for a batch of feature vectors."""
        ...


class PredictorError(AcquireError):
    """The predictor returned something that breaks its contract (wrong keys or shapes)."""


@dataclass(frozen=True, eq=False)
class LiveResult:
    """One detected burst and everything the live path made of it.

    sequence: the burst's number in the run (0, 1, ...); analysis: detector + fitter result
    (:class:`~angvel.instrument.signal.analysis.BurstResult`); skip_reason: "" or ``skipped: ...``;
    omega, omega_std (rad/s), R (px), flags: the predictor's estimate (None without a model or
    for a burst without features); latency_s: from the arrival of the burst's last sample at
    the host to publication (None offline).
    """

    sequence: int
    analysis: BurstResult
    skip_reason: str = ""
    omega: float | None = None
    omega_std: float | None = None
    R: float | None = None
    flags: int = 0
    latency_s: float | None = None

    @property
    def burst(self) -> Burst:
        """The detected burst (run sample indices)."""
        return self.analysis.burst

    @property
    def status(self) -> ResultStatus:
        """accepted, rejected or skipped."""
        if self.skip_reason:
            return ResultStatus.SKIPPED
        return ResultStatus.ACCEPTED if self.analysis.accepted else ResultStatus.REJECTED

    @property
    def accepted(self) -> bool:
        """True when the fit passed and features exist."""
        return self.status is ResultStatus.ACCEPTED

    @property
    def reason(self) -> str:
        """Why the burst is not accepted ("" when it is)."""
        return self.skip_reason or self.analysis.reason

    @property
    def has_omega(self) -> bool:
        """True when a predictor gave a finite Ω for this burst."""
        return self.omega is not None and math.isfinite(self.omega)

    def to_json(self, fs: float) -> dict:
        """A JSON-ready record: the fields of :meth:`BurstResult.to_json` plus ``sequence``,
        ``status``, ``omega``/``omega_std``/``R``, ``flags`` (names) with ``flag_bits`` (their
        integer) and ``latency_s``."""
        rec = self.analysis.to_json(fs)
        rec["sequence"] = self.sequence
        rec["status"] = self.status.value
        rec["reason"] = self.reason
        rec["omega"] = self.omega
        rec["omega_std"] = self.omega_std
        rec["R"] = self.R
        rec["flags"] = flag_names(self.flags)
        rec["flag_bits"] = self.flags
        rec["latency_s"] = self.latency_s
        return rec


@dataclass(frozen=True)
class LostSamples:
    """A bus notice: samples ``[start, stop)`` of the run that ``kind`` did not get
    ("processing": the detector fell behind the ring and saw NaN there instead)."""

    start: int
    stop: int
    kind: str
    reason: str


@dataclass(frozen=True)
class FitTask:
    """Everything a fit process needs for one call: the bursts to fit, in order (picklable;
    no shared state). The live worker hands over several bursts per call while the pool is
    busy, so the fixed cost of a call (two pickles, a pipe round trip, the pool's thread
    wake-ups in the host) is shared by them."""

    bursts: tuple[Burst, ...]
    fs: float
    schema: FeatureSchema
    preset: FitPreset
    seed: int


def fit_task(task: FitTask) -> list[BurstResult]:
    """Fit the task's bursts one after the other (runs in a fit process): each with the call
    ``angvel analyze`` makes, :func:`~angvel.instrument.signal.analysis.analyze_burst`, so a
    burst's result does not depend on the bursts it was sent with."""
    return [analyze_burst(b, task.fs, task.schema, task.preset, task.seed) for b in task.bursts]


def skipped(sequence: int, burst: Burst, reason: str) -> LiveResult:
    """A result for a burst that was not fitted (``reason``: ``skipped: ...``)."""
    return LiveResult(sequence, BurstResult(burst, None, None), skip_reason=reason)


def attach_estimates(results: Sequence[LiveResult], predictor: OmegaPredictor | None) -> list[LiveResult]:
    """Run ``predictor`` once on the features of the accepted results (one batch) and return
    the results with Ω, its std, R and flags filled in. Without a predictor the results are
    returned unchanged. Raises PredictorError if the predictor breaks its contract; an
    exception the predictor itself raises propagates."""
    out = list(results)
    if predictor is None:
        return out
    idx = [i for i, r in enumerate(out) if r.accepted]
    if not idx:
        return out
    feats = np.stack([out[i].analysis.features for i in idx])  # type: ignore[misc]
    n_samples = np.array([out[i].burst.core_stop - out[i].burst.core_start for i in idx], dtype=np.int64)
    reparam = [out[i].analysis.reparam_features for i in idx]
    pred = predictor.predict(feats, n_samples=n_samples, reparam=reparam)
    cols = {}
    for key in PREDICTION_KEYS:
        if key not in pred:
            raise PredictorError(f"predictor returned no {key!r} (keys: {sorted(pred)})")
        col = np.asarray(pred[key])
        if col.shape != (len(idx),):
            raise PredictorError(f"predictor's {key!r} has shape {col.shape}, expected ({len(idx)},)")
        cols[key] = col
    for j, i in enumerate(idx):
        out[i] = replace(
            out[i],
            omega=float(cols["omega"][j]),
            omega_std=float(cols["omega_std"][j]),
            R=float(cols["R"][j]),
            flags=int(cols["flags"][j]),
        )
    return out
