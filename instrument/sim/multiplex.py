"""Two probe patterns multiplexed in time (paper Sec. 7: probing the flow "with multiple,
potentially multiplexed, light patterns … by changing the patterns as a function of time").

Two ways of taking turns, each limited by its device (numbers from the facts sheets):

- ``"alternate"`` — the SLM switches the hologram between bursts: pattern 1 is shown for a
  dwell T, then pattern 2 for T, and so on. After every switch the liquid crystal needs a
  settle time t_s before the new pattern is there. A burst of duration τ is analysed under the
  pattern that is lit, settled, for all of it; with arrivals uniform in time (Poisson) each
  pattern gets (T − t_s − τ)/(2T) of the bursts and (t_s + τ)/T are lost (they start in a
  settle or straddle a switch). The settle time is not a device figure: the SLM facts sheet
  (Sec. 3, pitfall 5) lists the waits host libraries use — 0.15 s (SpatialLightModulator.jl),
  0.2 s (slmPy), 0.3 s (slmsuite), openwfs 2 + 1 frames — and says to measure the
  flip-to-light latency once with a photodiode; 0.2 s is also the rig's ``[slm] settle_s``.
- ``"within_burst"`` — a DMD in the probe path shows the two binary patterns in turn at the
  pattern rate f_p (patterns per second, both together), so every burst is sampled
  alternately under each. DLP4500/DLPC350 facts (DLPC350 facts Sec. 2.4 and 4): binary
  patterns up to 4225 Hz (TI's product figure, the paper's; the datasheet says "up to 4 kHz";
  the 235 µs 1-bit minimum exposure allows ≈ 4255 Hz); exposure = period, or exposure ≤
  period − 230 µs with a black fill (a dark gap) after the pattern; streaming through the
  video port gives 24 planes × 60 Hz = 1440 Hz. Pattern k (k = 0, 1, 0, 1, …) is lit during
  [k/f_p, k/f_p + exposure); a sample at t belongs to the pattern lit at t, samples in a dark
  gap to none. Each pattern then sees exposure·f_p/2 of the samples, each pattern revisits
  every 2/f_p s, and the DAQ should be triggered by the DMD (TRIG_OUT) so that the phase of
  the switching is known.

Times in s, rates in Hz. Nothing here draws random numbers; the fractions are expectations
over uniform arrival times.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from angvel.instrument.checks import nonnegative_float, positive_float
from angvel.instrument.errors import ParameterError
from angvel.instrument.sim.beams import Beam

#: The multiplexing modes (module docstring).
MULTIPLEX_MODES = ("alternate", "within_burst")
#: Highest binary pattern rate of the DLP4500, Hz (TI's product figure; DLPC350 facts Sec. 4).
DMD_MAX_PATTERN_RATE_HZ = 4225.0
#: Binary pattern rate when the frames stream through the video port: 24 planes × 60 Hz.
DMD_VIDEO_PORT_PATTERN_RATE_HZ = 1440.0
#: Shortest 1-bit exposure of the DLPC350, s (TI SDK ``MININUM()``; DLPC350 facts Sec. 2.4).
DMD_MIN_EXPOSURE_S = 235e-6
#: An exposure shorter than its period must be at least this much shorter, s (black fill).
DMD_MIN_DARK_S = 230e-6
#: The SLM settle waits seen in host code, s (SLM facts Sec. 3): SpatialLightModulator.jl,
#: slmPy, slmsuite. Not a measured liquid-crystal response.
SLM_SETTLE_SEEN_S = (0.15, 0.2, 0.3)


@dataclass(frozen=True)
class PatternShare:
    """What each pattern of a pair sees: ``first`` and ``second`` (fractions, 0 … 1) and the
    ``lost`` rest; ``of``: ``"bursts"`` (fractions of the bursts that arrive) or ``"samples"``
    (fractions of the samples, or of the time)."""

    first: float
    second: float
    lost: float
    of: str


@dataclass(frozen=True)
class MultiplexedPair:
    """Two probe beams shown in turn (module docstring).

    first, second: the two beams (distinct); mode: ``"alternate"`` or ``"within_burst"``;
    alternate: ``dwell_s`` T, how long each pattern is shown, s, and ``settle_s`` t_s, the
    settle time after each switch, s (0 ≤ t_s < T); within_burst: ``pattern_rate_hz`` f_p,
    binary patterns per second (both patterns together; ≤ 4225 Hz) and ``dark_s``, the dark
    gap at the end of each pattern period, s (0, or ≥ 230 µs; the exposure 1/f_p − dark must
    be ≥ 235 µs). The fields of the other mode are ignored (and not described).
    Raises ParameterError naming the value.
    """

    first: Beam
    second: Beam
    mode: str = "alternate"
    dwell_s: float = 1.0
    settle_s: float = 0.2
    pattern_rate_hz: float = DMD_MAX_PATTERN_RATE_HZ
    dark_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("first", "second"):
            if not isinstance(getattr(self, name), Beam):
                raise ParameterError(f"multiplex.{name} must be a Beam, got {getattr(self, name)!r}")
        if self.first.cache_key() == self.second.cache_key():
            raise ParameterError(f"multiplex: the two patterns are the same beam {self.first.describe()!r}")
        if self.mode not in MULTIPLEX_MODES:
            raise ParameterError(f"multiplex.mode must be one of {MULTIPLEX_MODES}, got {self.mode!r}")
        if self.mode == "alternate":
            dwell = positive_float("multiplex.dwell_s", self.dwell_s)
            settle = nonnegative_float("multiplex.settle_s", self.settle_s)
            if settle >= dwell:
                raise ParameterError(
                    f"multiplex.settle_s = {settle!r} s must be shorter than dwell_s = {dwell!r} s "
                    "(no settled time would be left)"
                )
            object.__setattr__(self, "dwell_s", dwell)
            object.__setattr__(self, "settle_s", settle)
            return
        rate = positive_float("multiplex.pattern_rate_hz", self.pattern_rate_hz)
        if rate > DMD_MAX_PATTERN_RATE_HZ:
            raise ParameterError(
                f"multiplex.pattern_rate_hz must be <= {DMD_MAX_PATTERN_RATE_HZ:g} Hz (the DLP4500's "
                f"binary pattern rate), got {self.pattern_rate_hz!r}"
            )
        dark = nonnegative_float("multiplex.dark_s", self.dark_s)
        if 0.0 < dark < DMD_MIN_DARK_S:
            raise ParameterError(
                f"multiplex.dark_s must be 0 or >= {DMD_MIN_DARK_S * 1e6:g} us (DLPC350: exposure = period, "
                f"or exposure <= period - 230 us), got {self.dark_s!r}"
            )
        exposure = 1.0 / rate - dark
        if exposure < DMD_MIN_EXPOSURE_S * (1.0 - 1e-12):
            raise ParameterError(
                f"multiplex: the exposure 1/pattern_rate_hz - dark_s = {exposure * 1e6:.1f} us is shorter than the "
                f"DLPC350's 1-bit minimum {DMD_MIN_EXPOSURE_S * 1e6:g} us (pattern_rate_hz = {rate:g}, "
                f"dark_s = {dark:g})"
            )
        object.__setattr__(self, "pattern_rate_hz", rate)
        object.__setattr__(self, "dark_s", dark)

    # -- timing ----------------------------------------------------------------------------------
    @property
    def period_s(self) -> float:
        """Time from one switch to the next, s: T (alternate) or 1/f_p (within_burst)."""
        return self.dwell_s if self.mode == "alternate" else 1.0 / self.pattern_rate_hz

    @property
    def lit_s(self) -> float:
        """Usable time of each period, s: T − t_s (alternate) or the exposure 1/f_p − dark."""
        if self.mode == "alternate":
            return self.dwell_s - self.settle_s
        return 1.0 / self.pattern_rate_hz - self.dark_s

    @property
    def duty_cycle(self) -> float:
        """Fraction of the time some pattern is usable (both patterns together)."""
        return self.lit_s / self.period_s

    @property
    def revisit_s(self) -> float:
        """Time between the starts of two turns of one pattern, s (2 periods)."""
        return 2.0 * self.period_s

    def pattern_at(self, t: np.ndarray) -> np.ndarray:
        """Which pattern is usable at times ``t`` (s, from the start of a turn of ``first``):
        0 (first), 1 (second) or −1 (settling or dark), as an int array of t's shape.
        Raises ParameterError for non-finite or negative times."""
        t = np.asarray(t, dtype=np.float64)
        if t.size and (not np.all(np.isfinite(t)) or t.min() < 0):
            raise ParameterError("multiplex: times must be finite and >= 0 s")
        period = self.period_s
        k = np.floor(t / period)
        into = t - k * period
        usable = (into >= self.settle_s) if self.mode == "alternate" else (into < self.lit_s)
        return np.where(usable, (k % 2).astype(np.int64), -1)

    # -- shares ----------------------------------------------------------------------------------
    def sample_share(self, fs: float | None = None) -> PatternShare:
        """Fractions of the samples (equivalently of the time) under each pattern: lit/(2·period)
        each, the settle or dark rest lost. fs: the DAQ rate, Hz; for ``within_burst`` it is
        required and must give at least one sample per exposure (fs·exposure ≥ 1).
        Raises ParameterError for a missing or too low fs."""
        if self.mode == "within_burst":
            if fs is None:
                raise ParameterError("multiplex: a within_burst share needs the sample rate fs (Hz)")
            rate = positive_float("fs", fs)
            if rate * self.lit_s < 1.0:
                raise ParameterError(
                    f"multiplex: fs = {fs!r} Hz gives {rate * self.lit_s:.3f} samples per {self.lit_s * 1e6:.0f} us "
                    "exposure; each pattern turn needs at least one sample"
                )
        elif fs is not None:
            positive_float("fs", fs)
        each = 0.5 * self.duty_cycle
        return PatternShare(first=each, second=each, lost=1.0 - 2.0 * each, of="samples")

    def samples_per_turn(self, fs: float) -> float:
        """Mean samples of one pattern turn, fs·lit (s·Hz). Raises ParameterError for fs ≤ 0."""
        return positive_float("fs", fs) * self.lit_s

    def turns_per_burst(self, burst_duration_s: float) -> float:
        """Mean turns of each pattern within a burst of duration τ, τ/(2·period). Raises
        ParameterError for τ ≤ 0."""
        return positive_float("burst_duration_s", burst_duration_s) / self.revisit_s

    def burst_share(self, burst_duration_s: float) -> PatternShare:
        """Fractions of the arriving bursts (duration τ, s) analysed under each pattern.

        alternate: a burst counts for the pattern that is lit and settled for all of it:
        max(0, T − t_s − τ)/(2T) each, the rest lost. within_burst: every burst is seen by both
        patterns (first = second = 1, lost = 0) provided it spans one revisit, τ ≥ 2/f_p.
        Raises ParameterError for τ ≤ 0 or, within a burst, τ < 2/f_p.
        """
        tau = positive_float("burst_duration_s", burst_duration_s)
        if self.mode == "within_burst":
            if tau < self.revisit_s:
                raise ParameterError(
                    f"multiplex: a {tau * 1e3:.3f} ms burst is shorter than one turn of both patterns "
                    f"({self.revisit_s * 1e3:.3f} ms at {self.pattern_rate_hz:g} Hz)"
                )
            return PatternShare(first=1.0, second=1.0, lost=0.0, of="bursts")
        each = max(0.0, self.dwell_s - self.settle_s - tau) / (2.0 * self.dwell_s)
        return PatternShare(first=each, second=each, lost=1.0 - 2.0 * each, of="bursts")

    def describe(self) -> dict:
        """The pair as a plain dict: the beams' descriptions and the mode's timing."""
        d: dict = {"mode": self.mode, "first": self.first.describe(), "second": self.second.describe()}
        if self.mode == "alternate":
            d.update(dwell_s=self.dwell_s, settle_s=self.settle_s)
        else:
            d.update(pattern_rate_hz=self.pattern_rate_hz, dark_s=self.dark_s)
        return d

