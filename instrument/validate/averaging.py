"""From the detector's samples to one value per DMD frame (paper Sec. 3.1).

The paper smoothed the signal with a 5th-order Butterworth low-pass at 50 Hz and averaged the
middle 4 s of each 4.44 s frame (f_dmd = 0.225 Hz). At another frame rate f the same recipe is
scaled: cutoff 50 Hz × f/0.225 Hz (the filter settles in the same fraction of a frame) and the
middle 4/4.44 = 90 % of each frame. The filter is applied forwards and backwards
(``scipy.signal.sosfiltfilt``: no delay that would shift frame boundaries). The dark level
(all mirrors off) is measured before and after the video and subtracted, interpolated
linearly in time in between, so that a burst starts and ends at zero as the simulated one does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from angvel.instrument.errors import ParameterError
from angvel.instrument.validate.rig import Recording

#: The paper's DMD frame rate, Hz.
PAPER_FRAME_RATE_HZ = 0.225
#: The paper's low-pass cutoff (Hz) and order.
PAPER_CUTOFF_HZ = 50.0
PAPER_ORDER = 5
#: The paper averaged the middle 4 s of each 1/0.225 s frame.
PAPER_MIDDLE_FRACTION = 4.0 * PAPER_FRAME_RATE_HZ
#: Fewest samples a frame's averaging window may hold.
MIN_WINDOW_SAMPLES = 8


class AveragingError(ParameterError):
    """The frame averaging cannot work at these rates (cutoff above Nyquist, windows too short)."""


@dataclass(frozen=True)
class FrameAveraging:
    """Low-pass (``order``, ``cutoff_hz``) then mean over the middle ``middle_fraction`` of
    each frame of ``frame_rate_hz``."""

    frame_rate_hz: float
    cutoff_hz: float
    order: int = PAPER_ORDER
    middle_fraction: float = PAPER_MIDDLE_FRACTION

    @classmethod
    def for_frame_rate(cls, frame_rate_hz: float) -> "FrameAveraging":
        """The paper's recipe scaled to ``frame_rate_hz`` (module docstring)."""
        if not (math.isfinite(frame_rate_hz) and frame_rate_hz > 0):
            raise AveragingError(f"frame rate must be > 0 Hz, got {frame_rate_hz!r}")
        return cls(frame_rate_hz, PAPER_CUTOFF_HZ * frame_rate_hz / PAPER_FRAME_RATE_HZ)

    def check(self, fs_hz: float) -> None:
        """Raise AveragingError if the cutoff is not below fs/2 or a window has fewer than
        MIN_WINDOW_SAMPLES samples at the DAQ rate ``fs_hz``."""
        if self.cutoff_hz >= 0.5 * fs_hz:
            raise AveragingError(
                f"frame rate {self.frame_rate_hz:g} Hz is too fast for a DAQ at {fs_hz:g} Hz: the scaled "
                f"low-pass cutoff 50 Hz x {self.frame_rate_hz:g}/{PAPER_FRAME_RATE_HZ:g} = {self.cutoff_hz:g} Hz "
                f"is not below fs/2 = {0.5 * fs_hz:g} Hz"
            )
        n = self.middle_fraction * fs_hz / self.frame_rate_hz
        if n < MIN_WINDOW_SAMPLES:
            raise AveragingError(
                f"at {fs_hz:g} Hz a frame's averaging window holds {n:.1f} samples (< {MIN_WINDOW_SAMPLES})"
            )

    def smooth(self, samples: np.ndarray, fs_hz: float) -> np.ndarray:
        """The zero-phase low-passed signal."""
        sos = signal.butter(self.order, self.cutoff_hz, fs=fs_hz, output="sos")
        return signal.sosfiltfilt(sos, samples)

    def frame_values(self, recording: Recording) -> tuple[np.ndarray, np.ndarray]:
        """(values, smoothed): the background-subtracted mean of each frame's middle window
        (V, one per binary frame) and the smoothed signal.

        Raises AveragingError if a frame's window falls outside the recording.
        """
        fs = recording.fs_hz
        self.check(fs)
        smoothed = self.smooth(recording.samples, fs)
        t_mid, dark = [], []
        for a, b in (recording.dark_before_s, recording.dark_after_s):
            # leave out the filter's settling at either end of a dark stretch
            margin = 0.5 * (1.0 - self.middle_fraction) * (b - a)
            i0, i1 = int(math.ceil((a + margin) * fs)), int(math.floor((b - margin) * fs))
            if i1 - i0 < MIN_WINDOW_SAMPLES:
                raise AveragingError(f"the dark stretch {a:.4g}–{b:.4g} s is too short to measure the background")
            t_mid.append(0.5 * (a + b))
            dark.append(float(smoothed[i0:i1].mean()))
        d = recording.frame_duration_s
        edge = 0.5 * (1.0 - self.middle_fraction) * d
        starts = np.ceil((recording.frame_start_s + edge) * fs).astype(np.int64)
        stops = np.floor((recording.frame_start_s + d - edge) * fs).astype(np.int64) + 1
        if starts.min() < 0 or stops.max() > smoothed.size or np.any(stops - starts < 1):
            raise AveragingError("a frame's averaging window falls outside the recording")
        csum = np.concatenate([[0.0], np.cumsum(smoothed)])
        means = (csum[stops] - csum[starts]) / (stops - starts)
        centre = recording.frame_start_s + 0.5 * d
        background = np.interp(centre, t_mid, dark)
        return means - background, smoothed
