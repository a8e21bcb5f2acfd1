"""The LightCrafter's video port as a pixel-exact full-screen window (the real rig's path).

The DLPC350 takes its binary patterns only from the video port (DLPC350 facts Sec. 3): each
24-bit 912 × 1140 frame of a :class:`~angvel.drivers.dmd.video.DmdVideo` must reach it unscaled at
60 Hz. :class:`QtVideoPort` shows the frames of ``video.display_schedule()`` on the
LightCrafter's screen, each for its number of VSYNC intervals, and records when each one was
put on screen (its flip time on the host's monotonic clock: when the window was painted, before
any read-back check). The first frame of every video
is read back and checked bit for bit (``verify="first"``; "all" checks every frame, "none"
none).

Limitation: a Qt widget is repainted when the event loop gets to it; the flip is not locked to
the display's VSYNC. That is fine for the paper's slow HOLD playback (4.44 s per frame, of
which only the middle 4 s are used) but not for VSYNC_24 (1440 binary frames/s), which needs
an exclusive, vsync-locked full-screen swap chain this module does not provide.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from angvel.drivers.dmd.errors import DmdParameterError
from angvel.drivers.dmd.video import DmdVideo

if TYPE_CHECKING:  # imported on open only: importing the DMD drivers needs no Qt module
    from angvel.drivers.display.qt import ScreenSink

_VERIFY = ("first", "all", "none")


@dataclass(frozen=True)
class PlayRecord:
    """When each video frame went on screen: ``flip_s`` (host monotonic clock, s, one per
    video frame) and the nominal ``vsync_s`` = 1/video rate."""

    flip_s: np.ndarray
    vsync_s: float


class QtVideoPort:
    """Frames of DMD videos on ``screen`` (the LightCrafter's HDMI output).

    verify: "first", "all" or "none" (read-back checks); sink: what is plugged into the screen
    (:data:`angvel.drivers.display.qt.ScreenSink`: on a rig of simulated devices, the emulated
    DLPC350's video input). Raises DmdParameterError for an unknown verify mode;
    ScreenNotFoundError / DisplayGeometryError on open (the screen must be 912 × 1140 px).
    """

    def __init__(self, screen: str | int, *, verify: str = "first", sink: ScreenSink | None = None) -> None:
        if verify not in _VERIFY:
            raise DmdParameterError(f"verify must be one of {_VERIFY}, got {verify!r}")
        self._screen = screen
        self._verify = verify
        self._sink = sink
        self._display = None

    def open(self) -> None:
        """Open the full-screen window, showing a dark frame."""
        from angvel.drivers.display.qt import PixelExactDisplay

        if self._display is None:
            display = PixelExactDisplay(self._screen, verify=True, sink=self._sink)
            display.open()
            self._display = display
            self.blank(shape=(display.screen.height, display.screen.width, 3))

    def close(self) -> None:
        """Close the window (idempotent)."""
        display, self._display = self._display, None
        if display is not None:
            display.close()

    def blank(self, shape: tuple[int, int, int] = (1140, 912, 3)) -> None:
        """Show an all-dark frame (every mirror off)."""
        self._show(np.zeros(shape, dtype=np.uint8), verify=True)

    def _show(self, frame: np.ndarray, verify: bool) -> float:
        """Show ``frame``; returns when it was painted (host monotonic clock, s)."""
        if self._display is None:
            self.open()
        assert self._display is not None
        self._display.verify = verify
        self._display.show(frame)
        return self._display.shown_at

    def play(self, video: DmdVideo) -> PlayRecord:
        """Show every frame of ``video`` for its VSYNC count, then a dark frame; returns the
        flip times. Blocks for the video's duration."""
        vsync = 1.0 / video.playback.video_rate_hz
        flips = []
        due = time.monotonic()
        for n, (i, hold) in enumerate(video.display_schedule()):
            verify = self._verify == "all" or (self._verify == "first" and n == 0)
            flips.append(self._show(video.video_frame(i), verify))
            due += hold * vsync
            time.sleep(max(0.0, due - time.monotonic()))
        self.blank(video.shape)
        return PlayRecord(np.array(flips, dtype=np.float64), vsync)
