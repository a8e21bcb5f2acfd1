"""The photodetector and its noise: 1/f-ish drifts of laser power and dark level, white RIN
and white detector noise (the bench's equation for V(t), see :mod:`angvel.drivers.bench`)."""

from __future__ import annotations

import math

import numpy as np
from angvel.drivers.bench.imperfections import BenchImperfections, BenchOptics
from angvel.instrument.checks import nonnegative_float, positive_float
from scipy import signal


class OneOverFDrift:
    """A 1/f-ish random drift: the sum of AR(1) processes with time constants ``taus_s``
    (equal variance each), sampled at ``rate_hz`` and interpolated linearly; rms ``rms``.
    Values must be asked for at non-decreasing times (a stream)."""

    def __init__(
        self,
        rms: float,
        rng: np.random.Generator,
        taus_s: tuple[float, ...] = (0.01, 0.1, 1.0, 10.0, 100.0),
        rate_hz: float = 1000.0,
    ) -> None:
        self.rms = nonnegative_float("drift rms", rms)
        self._rng = rng
        self._rate = positive_float("drift rate_hz", rate_hz)
        self._a = np.exp(-1.0 / (self._rate * np.asarray(taus_s, dtype=np.float64)))
        self._sigma = self.rms / math.sqrt(len(taus_s))
        self._state = self._sigma * rng.standard_normal(len(taus_s))
        self._k0 = 0
        self._values = np.array([self._state.sum()])

    def values(self, t: np.ndarray) -> np.ndarray:
        """The drift at times ``t`` (s, non-decreasing, not before the last call's start)."""
        if self.rms == 0.0 or t.size == 0:
            return np.zeros(t.size)
        need = int(math.ceil(float(t[-1]) * self._rate)) + 1
        have = self._k0 + self._values.size
        if need >= have:
            m = need - have + 1
            w = self._rng.standard_normal((m, self._a.size))
            new = np.empty((m, self._a.size))
            for j, a in enumerate(self._a):
                b = [math.sqrt(1.0 - a * a) * self._sigma]
                new[:, j], zf = signal.lfilter(b, [1.0, -a], w[:, j], zi=[a * self._state[j]])
                self._state[j] = new[-1, j]
            self._values = np.concatenate([self._values, new.sum(axis=1)])
        keep = max(0, int(math.floor(float(t[0]) * self._rate)) - self._k0)
        self._values = self._values[keep:]
        self._k0 += keep
        return np.interp(t * self._rate, self._k0 + np.arange(self._values.size), self._values)


class Photodetector:
    """The photodiode and its amplifier: V = G·P·(1 + d + n_RIN) + V_dark + v + n (module
    docstring). rng: seeded generator (split into four streams)."""

    def __init__(self, optics: BenchOptics, imperfections: BenchImperfections, rng: np.random.Generator) -> None:
        self.gain = optics.gain_v_per_w
        self.dark_v = optics.dark_v
        self.imp = imperfections
        r_rin, r_noise, r_pd, r_od = rng.spawn(4)
        self._rng_rin, self._rng_noise = r_rin, r_noise
        self._power_drift = OneOverFDrift(imperfections.power_drift_rms, r_pd)
        self._offset_drift = OneOverFDrift(imperfections.offset_drift_rms_v, r_od)

    def volts(self, power_w: np.ndarray, t: np.ndarray, fs_hz: float) -> np.ndarray:
        """Detector output, V, for optical power ``power_w`` (W) at times ``t`` (s) sampled at fs."""
        imp = self.imp
        bandwidth = math.sqrt(0.5 * fs_hz)  # white noise of one-sided density S has std S·√(fs/2)
        rel = 1.0 + self._power_drift.values(t)
        if imp.rin_per_rthz > 0:
            rel = rel + imp.rin_per_rthz * bandwidth * self._rng_rin.standard_normal(t.size)
        v = self.gain * power_w * rel + self.dark_v + self._offset_drift.values(t)
        if imp.noise_v_per_rthz > 0:
            v = v + imp.noise_v_per_rthz * bandwidth * self._rng_noise.standard_normal(t.size)
        return v
