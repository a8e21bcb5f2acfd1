"""The regressor's input: a named, versioned feature schema (paper Sec. 4.2).

Schema ``angvel.features.v1`` has 29 numbers for l = ±4 (8 Gaussian slots): fit quality
(r², normalized max error), the rect-effective time, the burst duration (10 %–90 % of the
cumulative area), the 8 amplitudes normalized to the largest, the 7 centre offsets relative
to the earliest centre, the 8 widths, the peak SNR and the number of Gaussians of the first
fit. Gaussians are ordered by centre; unused slots are zero. A model file declares the
schema (name, version, slot count) it was trained on, and the runtime refuses another.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from instrument.errors import ParameterError
from instrument.signal.fitter import GaussianFit

SCHEMA_NAME = "angvel.features"
SCHEMA_VERSION = 1


@dataclass(frozen=True)
class FeatureSchema:
    """Names, units and order of the feature vector for ``slots`` Gaussian slots (= 2|l|)."""

    slots: int = 8

    def __post_init__(self) -> None:
        if not isinstance(self.slots, int) or self.slots < 1:
            raise ParameterError(f"feature schema slots must be a positive integer, got {self.slots!r}")

    @property
    def id(self) -> str:
        """Identifier stored in model files, e.g. ``angvel.features.v1/8``."""
        return f"{SCHEMA_NAME}.v{SCHEMA_VERSION}/{self.slots}"

    @property
    def fields(self) -> list[tuple[str, str]]:
        """(name, unit) of each feature, in order."""
        k = self.slots
        out = [("r2", "1"), ("max_error", "1 (of burst peak)"), ("rect_time", "s"), ("duration_10_90", "s")]
        out += [(f"amplitude_{i}", "1 (of largest)") for i in range(1, k + 1)]
        out += [(f"centre_offset_{i}", "s (after the earliest centre)") for i in range(2, k + 1)]
        out += [(f"width_{i}", "s") for i in range(1, k + 1)]
        out += [("peak_snr", "1"), ("n_gaussians_first", "count")]
        return out

    @property
    def names(self) -> list[str]:
        """Feature names in order."""
        return [n for n, _ in self.fields]

    def __len__(self) -> int:
        return 3 * self.slots + 5

    def as_dict(self) -> dict:
        """Schema description for model cards and result files."""
        return {"id": self.id, "name": SCHEMA_NAME, "version": SCHEMA_VERSION, "slots": self.slots,
                "fields": [{"name": n, "unit": u} for n, u in self.fields]}


def feature_vector(fit: GaussianFit, schema: FeatureSchema) -> np.ndarray:
    """The feature vector (float64, len(schema)) of an accepted fit.

    Raises ParameterError for a rejected fit, a fit with more Gaussians than slots, or
    non-finite values (which a model must never see).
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
    v = np.concatenate([[fit.r2, fit.max_error, fit.rect_time, fit.duration], amp, off, wid,
                        [fit.peak_snr, float(fit.n_gaussians_first)]])
    if not np.all(np.isfinite(v)):
        raise ParameterError(f"non-finite feature values: {dict(zip(schema.names, v.tolist()))}")
    return v
