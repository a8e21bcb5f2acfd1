"""The simulated photodetector a simulated DAQ samples, and its noise: 1/f-ish drifts of laser
power and dark level, white relative intensity noise (RIN) and white detector noise.

    V(t) = G·P(t)·(1 + d(t) + n_RIN(t)) + V_dark + v(t) + n(t)   (V)

with P the optical power on the photodiode (W), G = responsivity × load (V/W), d a 1/f-ish
drift of the laser power, n_RIN white RIN, V_dark the output with no light, v a 1/f-ish drift
of the dark level and n white detector noise. The virtual bench (:mod:`angvel.drivers.bench`)
shines its mirrors' light on it; the bench DAQ made by the DAQ registry
(:class:`angvel.drivers.daq.sim.bench.BenchDaq`) samples it in the dark.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from angvel.instrument.checks import nonnegative_float, positive_float
from angvel.instrument.errors import ParameterError

__all__ = ["DARK_V", "NOISE_NAMES", "DetectorNoise", "OneOverFDrift", "Photodetector"]

#: The bench photodetector's output with no light, V.
DARK_V = 5e-3
#: The named noise sets (:meth:`DetectorNoise.named`), as the bench's imperfections name them.
NOISE_NAMES = ("default", "none")


@dataclass(frozen=True)
class DetectorNoise:
    """The photodetector's noise levels (module docstring).

    rin_per_rthz: white relative intensity noise, 1/√Hz (one-sided); noise_v_per_rthz: white
    detector noise, V/√Hz; power_drift_rms: 1/f-ish relative laser-power drift, rms;
    offset_drift_rms_v: 1/f-ish drift of the dark level, V rms. The defaults are the virtual
    bench's (SNR 42 after the paper's 50 Hz smoothing, Sec. 3.1). Raises ParameterError for
    negative or non-finite values.
    """

    rin_per_rthz: float = 3.34e-3
    noise_v_per_rthz: float = 2e-6
    power_drift_rms: float = 5e-3
    offset_drift_rms_v: float = 2e-4

    def __post_init__(self) -> None:
        for name in ("rin_per_rthz", "noise_v_per_rthz", "power_drift_rms", "offset_drift_rms_v"):
            nonnegative_float(name, getattr(self, name))

    @classmethod
    def named(cls, name: str) -> DetectorNoise:
        """``"default"`` (the documented levels) or ``"none"`` (a noiseless detector). Raises
        ParameterError otherwise."""
        if name == "default":
            return cls()
        if name == "none":
            return cls(0.0, 0.0, 0.0, 0.0)
        raise ParameterError(f"detector noise must be one of {', '.join(NOISE_NAMES)}, got {name!r}")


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
    docstring). noise: its :class:`DetectorNoise`; rng: seeded generator (split into four
    streams); gain_v_per_w: G, V/W (≥ 0); dark_v: V_dark, V. Raises ParameterError for a
    negative gain."""

    def __init__(self, noise: DetectorNoise, rng: np.random.Generator, *, gain_v_per_w: float,
                 dark_v: float = DARK_V) -> None:
        self.gain = nonnegative_float("gain_v_per_w", gain_v_per_w)
        self.dark_v = float(dark_v)
        self.noise = noise
        r_rin, r_noise, r_pd, r_od = rng.spawn(4)
        self._rng_rin, self._rng_noise = r_rin, r_noise
        self._power_drift = OneOverFDrift(noise.power_drift_rms, r_pd)
        self._offset_drift = OneOverFDrift(noise.offset_drift_rms_v, r_od)

    def volts(self, power_w: np.ndarray, t: np.ndarray, fs_hz: float) -> np.ndarray:
        """Detector output, V, for optical power ``power_w`` (W) at times ``t`` (s) sampled at fs."""
        noise = self.noise
        bandwidth = math.sqrt(0.5 * fs_hz)  # white noise of one-sided density S has std S·√(fs/2)
        rel = 1.0 + self._power_drift.values(t)
        if noise.rin_per_rthz > 0:
            rel = rel + noise.rin_per_rthz * bandwidth * self._rng_rin.standard_normal(t.size)
        v = self.gain * power_w * rel + self.dark_v + self._offset_drift.values(t)
        if noise.noise_v_per_rthz > 0:
            v = v + noise.noise_v_per_rthz * bandwidth * self._rng_noise.standard_normal(t.size)
        return v
