"""DMD validation videos: rendered transits packed into 24-bit video-port frames, with the
pattern sequence that makes the DLPC350 play them.

The DLPC350 cannot load images over USB at run time; binary frames reach it through its
video port (HDMI on the EVM) as 24-bit 912 × 1140 frames at 60 Hz. Two ways to play them:

* ``PlaybackMode.VSYNC_24``: 24 binary frames per video frame, one per bit plane in the
  device's plane order; a 24-entry VSYNC-triggered LUT shows them one after another within
  each 1/60 s frame — 1440 binary frames/s.
* ``PlaybackMode.HOLD``: one binary frame per video frame (written into all 24 planes, so the
  frame looks like a white disc on a monitor too); a 1-entry VSYNC-triggered LUT with a long
  exposure shows it, and the display holds each video frame for ``hold_s`` (the paper's
  0.225 Hz, 4.44 s per frame, to average the detector signal).

Frames are built on demand (:meth:`DmdVideo.video_frame`): a long hold-mode video would
otherwise need one 3 MB frame per sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Iterator

import numpy as np

from angvel.instrument.checks import integer, positive_float

from angvel.drivers.dmd import rules
from angvel.drivers.dmd.bitplanes import PLANES_PER_FRAME, set_planes_region, unpack_bit_planes
from angvel.drivers.dmd.commands import ExposurePeriod, LutTrigger, PatternLutEntry
from angvel.drivers.dmd.errors import DmdParameterError
from angvel.instrument.optics.dmd_geometry import BeamOnDmd
from angvel.instrument.optics.dmd_render import DiscTransit, RenderedTransit, render_transit
from angvel.drivers.dmd.sequence import PatternSequence

#: Paper Sec. 3.1: each frame played for 1/0.225 Hz = 4.44 s.
PAPER_FRAME_RATE_HZ = 0.225
#: Fraction of a VSYNC interval a held frame is exposed: a little is left for the VSYNC
#: to arrive before the entry has finished (inference; TI gives no margin).
HOLD_EXPOSURE_FRACTION = 0.995


class PlaybackMode(Enum):
    """How binary frames map onto video frames and the LUT."""

    VSYNC_24 = "vsync24"
    HOLD = "hold"


@dataclass(frozen=True)
class Playback:
    """Playback parameters.

    mode: :class:`PlaybackMode`; video_rate_hz: video-port frame rate, Hz (60 on the EVM);
    exposure_us: per-pattern exposure, µs (None: the whole period); hold_s: time each
    video frame is held in HOLD mode, s (default 1/0.225 Hz); leds: LED select bits of
    every LUT entry (bit 0 red, 1 green, 2 blue). Raises ParameterError for bad values.
    """

    mode: PlaybackMode = PlaybackMode.VSYNC_24
    video_rate_hz: float = rules.VIDEO_RATE_HZ
    exposure_us: int | None = None
    hold_s: float = 1.0 / PAPER_FRAME_RATE_HZ
    leds: int = 0b111

    def __post_init__(self) -> None:
        object.__setattr__(self, "mode", PlaybackMode(self.mode))
        object.__setattr__(
            self, "video_rate_hz", positive_float("video_rate_hz", self.video_rate_hz)
        )
        object.__setattr__(self, "hold_s", positive_float("hold_s", self.hold_s))
        if self.exposure_us is not None:
            object.__setattr__(self, "exposure_us", integer("exposure_us", self.exposure_us))
            if self.exposure_us <= 0:
                raise DmdParameterError(f"exposure_us must be > 0 µs, got {self.exposure_us}")
        if isinstance(self.leds, bool) or not isinstance(self.leds, int) or not 0 <= self.leds <= 7:
            raise DmdParameterError(f"leds must be an integer 0..7, got {self.leds!r}")

    @property
    def binary_per_video_frame(self) -> int:
        """Binary frames carried by one video frame (24 or 1)."""
        return PLANES_PER_FRAME if self.mode is PlaybackMode.VSYNC_24 else 1

    @property
    def vsyncs_per_video_frame(self) -> int:
        """VSYNC intervals the display shows each video frame for."""
        if self.mode is PlaybackMode.VSYNC_24:
            return 1
        return max(1, round(self.hold_s * self.video_rate_hz))

    @property
    def period_us(self) -> int:
        """Frame period of each LUT entry, µs."""
        budget = rules.vsync_budget_us(self.video_rate_hz)
        if self.mode is PlaybackMode.VSYNC_24:
            return math.floor(budget / PLANES_PER_FRAME)
        return math.floor(budget * HOLD_EXPOSURE_FRACTION)

    def sequence(self) -> PatternSequence:
        """The DLPC350 pattern sequence for this playback, checked against the device's rules.

        Raises DmdParameterError (naming the value) if the exposure is one the DLPC350
        forbids: below the 1-bit minimum of 235 µs, above the period, or within 230 µs of it.
        """
        period = self.period_us
        exposure = period if self.exposure_us is None else self.exposure_us
        black = exposure < period  # the mirrors must go dark for the rest of the period
        n = self.binary_per_video_frame
        entries = tuple(
            PatternLutEntry(
                trigger=LutTrigger.EXTERNAL_POSITIVE if k == 0 else LutTrigger.NONE,
                pattern_number=k,
                bit_depth=1,
                leds=self.leds,
                black_fill=black,
                # Swap to the next 24-plane buffer (the next video frame) at each VSYNC.
                buffer_swap=k == 0,
            )
            for k in range(n)
        )
        seq = PatternSequence(
            entries, ExposurePeriod(exposure, period), video_rate_hz=self.video_rate_hz
        )
        seq.check()
        return seq


@dataclass(frozen=True, eq=False)
class DmdVideo:
    """A validation video ready for the DMD.

    rendered: the transit's discs per binary frame; playback: how it is played; sequence:
    the pattern sequence to configure. Video frames are (rows, cols, 3) uint8 arrays, channels
    R, G, B, made on demand.
    """

    rendered: RenderedTransit
    playback: Playback
    sequence: PatternSequence

    @property
    def shape(self) -> tuple[int, int, int]:
        """(rows, cols, 3) of every video frame."""
        a = self.rendered.placement.array
        return (a.rows, a.columns, 3)

    @property
    def n_binary_frames(self) -> int:
        """Binary frames = samples of the transit."""
        return self.rendered.n_frames

    @property
    def n_video_frames(self) -> int:
        """Video frames to display."""
        per = self.playback.binary_per_video_frame
        return -(-self.n_binary_frames // per)

    @property
    def binary_frame_rate_hz(self) -> float:
        """Binary frames shown per second, Hz (1440 for VSYNC_24 at 60 Hz)."""
        p = self.playback
        return p.video_rate_hz * p.binary_per_video_frame / p.vsyncs_per_video_frame

    @property
    def duration_s(self) -> float:
        """Play-out time of the whole video, s."""
        p = self.playback
        return self.n_video_frames * p.vsyncs_per_video_frame / p.video_rate_hz

    def locate(self, k: int) -> tuple[int, int]:
        """(video frame, bit plane) that carries binary frame ``k``."""
        if not 0 <= k < self.n_binary_frames:
            raise DmdParameterError(f"binary frame {k} out of range 0..{self.n_binary_frames - 1}")
        per = self.playback.binary_per_video_frame
        return k // per, k % per

    def video_frame(self, i: int) -> np.ndarray:
        """Video frame ``i`` (0 … n_video_frames − 1) as (rows, cols, 3) uint8. Planes after
        the last binary frame are dark."""
        if (
            isinstance(i, bool)
            or not isinstance(i, (int, np.integer))
            or not 0 <= i < self.n_video_frames
        ):
            raise DmdParameterError(f"video frame {i!r} out of range 0..{self.n_video_frames - 1}")
        frame = np.zeros(self.shape, dtype=np.uint8)
        per = self.playback.binary_per_video_frame
        for k in range(i * per, min((i + 1) * per, self.n_binary_frames)):
            d = self.rendered.discs[k]
            planes = range(PLANES_PER_FRAME) if per == 1 else (k - i * per,)
            set_planes_region(frame, planes, d.row0, d.col0, d.mask)
        return frame

    def video_frames(self) -> Iterator[np.ndarray]:
        """Every video frame in display order."""
        for i in range(self.n_video_frames):
            yield self.video_frame(i)

    def binary_frame(self, k: int) -> np.ndarray:
        """Binary frame ``k`` as the DMD shows it, unpacked from its video frame: (rows, cols)
        bool."""
        i, plane = self.locate(k)
        return unpack_bit_planes(self.video_frame(i), plane + 1)[plane]

    def display_schedule(self) -> list[tuple[int, int]]:
        """For a pixel-exact display: (video frame index, VSYNCs to hold it) in order."""
        hold = self.playback.vsyncs_per_video_frame
        return [(i, hold) for i in range(self.n_video_frames)]


def make_video(
    transit: DiscTransit,
    playback: Playback | None = None,
    placement: BeamOnDmd | None = None,
) -> DmdVideo:
    """Render ``transit`` and prepare it for ``playback`` (default: VSYNC_24 at 60 Hz).

    placement: where the beam frame lies on the DMD (default: beam axis at the array centre,
    one px = the grid's pixel pitch). Raises DmdParameterError for a forbidden exposure and
    DmdVideoError for a transit that leaves the DMD or is sampled too coarsely — before any
    device is touched.
    """
    playback = playback if playback is not None else Playback()
    sequence = playback.sequence()
    rendered = render_transit(transit, placement)
    return DmdVideo(rendered, playback, sequence)


def hold_video(transit: DiscTransit, frame_rate_hz: float, placement: BeamOnDmd | None = None) -> DmdVideo:
    """The validation video of ``transit`` in HOLD playback: each binary frame held
    1/``frame_rate_hz`` s (a whole number of VSYNCs; :class:`Playback` checks it). The video
    maker a validation run on a LightCrafter uses (``ValidationRig.make_video``).
    Raises DmdParameterError / DmdVideoError as :func:`make_video` does."""
    return make_video(transit, Playback(mode=PlaybackMode.HOLD, hold_s=1.0 / frame_rate_hz), placement)
