"""The normalized maximum cross-correlation of paper Eq. 2.

max R̂_xy = max_m R_xy(m) / sqrt(R_xx(0) R_yy(0)),  R_xy(m) = Σ_n x_{n+m} y*_n,

over all lags m, the shorter signal implicitly zero-padded to the longer (N = the longer
length). The signals are used as they are (no mean removal), as in the paper, so two
non-negative bursts always correlate positively; 1 means identical up to scale and shift.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from angvel.instrument.errors import ParameterError


def _as_signal(name: str, v: np.ndarray) -> np.ndarray:
    a = np.asarray(v)
    if a.ndim != 1:
        raise ParameterError(f"{name} must be 1-D, got shape {a.shape}")
    if a.size == 0:
        raise ParameterError(f"{name} is empty")
    if np.iscomplexobj(a):
        a = a.astype(np.complex128)
    else:
        a = a.astype(np.float64)
    if not np.all(np.isfinite(a)):
        raise ParameterError(f"{name} contains non-finite samples")
    if not np.any(a):
        raise ParameterError(f"{name} is all zero: its autocorrelation is 0 and Eq. 2 is undefined")
    return a


def normalized_max_xcorr(x: np.ndarray, y: np.ndarray) -> float:
    """max over lags of R_xy / sqrt(R_xx(0) R_yy(0)) (Eq. 2), in [−1, 1] (real part for
    complex signals). Raises ParameterError for empty, non-1-D, non-finite or all-zero input.
    """
    a = _as_signal("x", x)
    b = _as_signal("y", y)
    rxy = signal.correlate(a, b, mode="full")
    norm = np.sqrt(np.vdot(a, a).real * np.vdot(b, b).real)
    return float(np.max(np.real(rxy)) / norm)
