"""The regressor's input: a named, versioned feature schema (paper Sec. 4.2).

Schema ``angvel.features.v1`` has 29 numbers for l = ±4 (8 Gaussian slots): fit quality
(r², normalized max error), the rect-effective time, the burst duration (10 %–90 % of the
cumulative area), the 8 amplitudes normalized to the largest, the 7 centre offsets relative
to the earliest centre, the 8 widths, the peak SNR and the number of Gaussians of the first
fit. Gaussians are ordered by centre; unused slots are zero.

Schema ``angvel.features.v2`` appends the burst's shape, which the fit summarizes only
partly: the detected core (baseline removed), lightly smoothed, resampled to 32 points and
divided by its maximum, and the natural log of the core's duration in s — an input that does
not depend on the random tails (see ``../shared/facts/REGRESSION_NOTES.md``).

A model file declares the schema (name, version, slot count) it was trained on, and the
runtime refuses another.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from angvel.instrument.errors import ParameterError
from angvel.instrument.signal.fitter import GaussianFit

SCHEMA_NAME = "angvel.features"
SCHEMA_VERSION = 1
SCHEMA_VERSIONS = (1, 2)
SHAPE_POINTS = 32


@dataclass(frozen=True)
class FeatureSchema:
    """Names, units and order of the feature vector for ``slots`` Gaussian slots (= 2|l|)
    and schema ``version`` (1 or 2)."""

    slots: int = 8
    version: int = SCHEMA_VERSION

    def __post_init__(self) -> None:
        if not isinstance(self.slots, int) or self.slots < 1:
            raise ParameterError(f"feature schema slots must be a positive integer, got {self.slots!r}")
        if self.version not in SCHEMA_VERSIONS:
            raise ParameterError(f"feature schema version must be one of {SCHEMA_VERSIONS}, got {self.version!r}")

    @classmethod
    def from_id(cls, schema_id: str) -> "FeatureSchema":
        """The schema of an identifier such as ``angvel.features.v2/8``."""
        try:
            name, slots = schema_id.rsplit("/", 1)
            base, v = name.rsplit(".v", 1)
            if base != SCHEMA_NAME:
                raise ValueError(base)
            return cls(slots=int(slots), version=int(v))
        except ValueError:
            raise ParameterError(f"not a feature schema identifier: {schema_id!r}") from None

    @property
    def id(self) -> str:
        """Identifier stored in model files, e.g. ``angvel.features.v1/8``."""
        return f"{SCHEMA_NAME}.v{self.version}/{self.slots}"

    @property
    def fields(self) -> list[tuple[str, str]]:
        """(name, unit) of each feature, in order."""
        k = self.slots
        out = [("r2", "1"), ("max_error", "1 (of burst peak)"), ("rect_time", "s"), ("duration_10_90", "s")]
        out += [(f"amplitude_{i}", "1 (of largest)") for i in range(1, k + 1)]
        out += [(f"centre_offset_{i}", "s (after the earliest centre)") for i in range(2, k + 1)]
        out += [(f"width_{i}", "s") for i in range(1, k + 1)]
        out += [("peak_snr", "1"), ("n_gaussians_first", "count")]
        if self.version >= 2:
            out += [(f"shape_{i}", "1 (of the core's maximum)") for i in range(1, SHAPE_POINTS + 1)]
            out += [("log_core_duration", "ln s")]
        return out

    @property
    def names(self) -> list[str]:
        """Feature names in order."""
        return [n for n, _ in self.fields]

    def __len__(self) -> int:
        return 3 * self.slots + 5 + (SHAPE_POINTS + 1 if self.version >= 2 else 0)

    def as_dict(self) -> dict:
        """Schema description for model cards and result files."""
        return {"id": self.id, "name": SCHEMA_NAME, "version": self.version, "slots": self.slots,
                "fields": [{"name": n, "unit": u} for n, u in self.fields]}


def burst_shape(core: np.ndarray, points: int = SHAPE_POINTS) -> np.ndarray:
    """The core (baseline removed, V) smoothed over 1/points of its length, resampled to
    ``points`` values at equal steps and divided by the largest: shape features of schema v2.
    Raises ParameterError for a core of fewer than 2 samples or without a positive value."""
    y = np.asarray(core, dtype=np.float64)
    if y.size < 2 or not np.all(np.isfinite(y)):
        raise ParameterError(f"a burst core of {y.size} samples has no shape")
    w = max(1, y.size // points)
    if w > 1:
        y = np.convolve(y, np.ones(w) / w, mode="same")
    t = np.linspace(0.0, y.size - 1.0, points)
    v = np.interp(t, np.arange(y.size), y)
    top = float(v.max())
    if not top > 0:
        raise ParameterError("a burst core without any positive sample has no shape")
    return v / top


def feature_vector(
    fit: GaussianFit, schema: FeatureSchema, core: np.ndarray | None = None, fs: float | None = None
) -> np.ndarray:
    """The feature vector (float64, len(schema)) of an accepted fit.

    core: the burst core with the baseline removed (V) and fs (Hz), needed by schema v2.
    Raises ParameterError for a rejected fit, a fit with more Gaussians than slots,
    a v2 schema without a core, or non-finite values (which a model must never see).
    """
    if not fit.accepted:
        raise ParameterError(f"no features for a rejected fit ({fit.reason})")
    k = schema.slots
    if fit.n_gaussians > k:
        raise ParameterError(f"fit has {fit.n_gaussians} Gaussians, more than the schema's {k} slots")
    amp = np.zeros(k)
    off = np.zeros(k - 1)
    wid = np.zeros(k)
    a = np.asarray(fit.amplitude)
    largest = float(np.max(a)) if a.size and np.max(a) > 0 else float(np.max(np.abs(a)))
    amp[: a.size] = a / largest
    c = np.asarray(fit.centre)
    off[: max(c.size - 1, 0)] = c[1:] - c[0]
    wid[: a.size] = np.asarray(fit.width)
    parts = [[fit.r2, fit.max_error, fit.rect_time, fit.duration], amp, off, wid,
             [fit.peak_snr, float(fit.n_gaussians_first)]]
    if schema.version >= 2:
        if core is None or fs is None:
            raise ParameterError("feature schema v2 needs the burst core and fs")
        parts += [burst_shape(core), [np.log(np.asarray(core).size / fs)]]
    v = np.concatenate(parts)
    if not np.all(np.isfinite(v)):
        raise ParameterError(f"non-finite feature values: {dict(zip(schema.names, v.tolist()))}")
    return v
