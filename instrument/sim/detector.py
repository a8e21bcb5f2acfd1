"""The photodetector and its electronics: from collected power to the sampled signal V(t).

Chain, each stage present only when the model asks for it (paper Eq. 1 has gain and white
noise; the rest models real rigs):

    s (px² × rel. intensity) ─ shot noise ─ × gain ─ + offset + white noise ─ low-pass ─ ADC ─▶ V

- gain: V per unit of s; offset: V; noise_std: V (white, Gaussian, before the low-pass: it
  is the amplifier's noise, band-limited by the filter).
- shot noise: the collected power is counted as photo-electrons, Poisson with mean
  ``s × shot_counts_per_unit``.
- low-pass: single-pole RC or Butterworth of a given order, cutoff in Hz, run with state so a
  stream filtered in blocks equals the stream filtered at once.
- ADC: ``adc_bits`` over ``adc_range`` (V): quantized, and clipped at the rails — clipping is
  physics here and every clipped sample is counted in :class:`DetectorState`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from angvel.instrument.checks import finite_float, integer, nonnegative_float, positive_float
from angvel.instrument.errors import ParameterError

LOWPASS_KINDS = ("single-pole", "butterworth")


@dataclass(frozen=True)
class LowPass:
    """An analog low-pass before the ADC. kind: "single-pole" | "butterworth";
    cutoff_hz: −3 dB frequency, Hz; order: Butterworth order (1–12)."""

    kind: str
    cutoff_hz: float
    order: int = 1

    def __post_init__(self) -> None:
        if self.kind not in LOWPASS_KINDS:
            raise ParameterError(
                f"detector.lowpass.kind must be one of {LOWPASS_KINDS}, got {self.kind!r}"
            )
        object.__setattr__(
            self, "cutoff_hz", positive_float("detector.lowpass.cutoff_hz", self.cutoff_hz)
        )
        order = integer("detector.lowpass.order", self.order)
        if not 1 <= order <= 12:
            raise ParameterError(f"detector.lowpass.order must be in 1..12, got {order}")
        object.__setattr__(self, "order", order)

    def sos(self, fs: float) -> np.ndarray:
        """Second-order sections of the digital equivalent at sample rate ``fs`` (Hz).

        Raises ParameterError if the cutoff is not below the Nyquist frequency.
        """
        if self.cutoff_hz >= fs / 2:
            raise ParameterError(
                f"detector.lowpass.cutoff_hz={self.cutoff_hz} must be below fs/2={fs / 2}"
            )
        if self.kind == "single-pole":
            a = math.exp(-2.0 * math.pi * self.cutoff_hz / fs)
            return signal.tf2sos([1.0 - a], [1.0, -a])
        return signal.butter(self.order, self.cutoff_hz, btype="low", fs=fs, output="sos")


@dataclass
class DetectorState:
    """What a detector carries from one block of samples to the next."""

    zi: np.ndarray | None = None
    clipped: int = 0
    samples: int = 0


@dataclass(frozen=True)
class DetectorModel:
    """Detector parameters (see module docstring for units). All optional stages are off by default."""

    gain: float = 1.0
    offset: float = 0.0
    noise_std: float = 0.0
    shot_counts_per_unit: float | None = None
    lowpass: LowPass | None = None
    adc_bits: int | None = None
    adc_range: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "gain", positive_float("detector.gain", self.gain))
        object.__setattr__(self, "offset", finite_float("detector.offset", self.offset))
        object.__setattr__(
            self, "noise_std", nonnegative_float("detector.noise_std", self.noise_std)
        )
        if self.shot_counts_per_unit is not None:
            object.__setattr__(
                self,
                "shot_counts_per_unit",
                positive_float("detector.shot_counts_per_unit", self.shot_counts_per_unit),
            )
        if (self.adc_bits is None) != (self.adc_range is None):
            raise ParameterError("detector.adc_bits and detector.adc_range must be given together")
        if self.adc_bits is not None:
            bits = integer("detector.adc_bits", self.adc_bits)
            if not 1 <= bits <= 32:
                raise ParameterError(f"detector.adc_bits must be in 1..32, got {bits}")
            object.__setattr__(self, "adc_bits", bits)
            try:
                lo, hi = self.adc_range  # type: ignore[misc]
            except (TypeError, ValueError):
                raise ParameterError(
                    f"detector.adc_range must be [low, high] in V, got {self.adc_range!r}"
                ) from None
            lo = finite_float("detector.adc_range[0]", lo)
            hi = finite_float("detector.adc_range[1]", hi)
            if hi <= lo:
                raise ParameterError(f"detector.adc_range must have low < high, got {self.adc_range!r}")
            object.__setattr__(self, "adc_range", (lo, hi))

    @property
    def is_noiseless(self) -> bool:
        """True when the detector adds no randomness."""
        return self.noise_std == 0.0 and self.shot_counts_per_unit is None

    def new_state(self, fs: float) -> DetectorState:
        """A detector at rest (filter settled on the offset), for a stream sampled at ``fs`` Hz."""
        state = DetectorState()
        if self.lowpass is not None:
            sos = self.lowpass.sos(fs)
            state.zi = signal.sosfilt_zi(sos) * self.offset
        return state

    def apply(
        self,
        power: np.ndarray,
        fs: float,
        rng: np.random.Generator | None,
        state: DetectorState | None = None,
    ) -> np.ndarray:
        """Detector output V (float64, volts) for collected power ``power`` sampled at ``fs`` Hz.

        rng: required when the model has noise (ParameterError otherwise). state: pass the
        same :class:`DetectorState` for consecutive blocks of one stream; None treats the
        block as a stream of its own.
        """
        fs = positive_float("fs", fs)
        if state is None:
            state = self.new_state(fs)
        if not self.is_noiseless and rng is None:
            raise ParameterError("a noisy detector needs an explicit numpy.random.Generator (rng)")
        s = np.asarray(power, dtype=np.float64)
        if self.shot_counts_per_unit is not None:
            k = self.shot_counts_per_unit
            s = rng.poisson(np.maximum(s, 0.0) * k) / k  # type: ignore[union-attr]
        v = s * self.gain
        if self.offset != 0.0:
            v = v + self.offset
        if self.noise_std > 0.0:
            v = v + rng.normal(0.0, self.noise_std, size=v.shape)  # type: ignore[union-attr]
        if self.lowpass is not None:
            v, state.zi = signal.sosfilt(self.lowpass.sos(fs), v, zi=state.zi)
        if self.adc_bits is not None:
            lo, hi = self.adc_range  # type: ignore[misc]
            levels = 2**self.adc_bits - 1
            lsb = (hi - lo) / levels
            code = np.rint((v - lo) / lsb)
            clipped = (code < 0) | (code > levels)
            state.clipped += int(np.count_nonzero(clipped))
            v = lo + np.clip(code, 0, levels) * lsb
        state.samples += v.size
        return v

    def describe(self) -> dict:
        """The model as a plain dict (the scene file's ``[detector]`` table)."""
        d: dict = {"gain": self.gain, "offset": self.offset, "noise_std": self.noise_std}
        if self.shot_counts_per_unit is not None:
            d["shot_counts_per_unit"] = self.shot_counts_per_unit
        if self.lowpass is not None:
            d["lowpass"] = {
                "kind": self.lowpass.kind,
                "cutoff_hz": self.lowpass.cutoff_hz,
                "order": self.lowpass.order,
            }
        if self.adc_bits is not None:
            d["adc_bits"] = self.adc_bits
            d["adc_range"] = list(self.adc_range)  # type: ignore[arg-type]
        return d
