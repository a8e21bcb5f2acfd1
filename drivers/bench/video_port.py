"""The simulated video port: the HDMI link into the DLPC350 emulator, on the bench clock."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from angvel.drivers.bench.clock import BenchClock
from angvel.drivers.dmd.emulator import MirrorState
from angvel.drivers.dmd.video import DmdVideo


def _read_only(frame: np.ndarray) -> np.ndarray:
    """``frame``, no longer writeable: the port's own frames never change once made, and the
    emulator knows a read-only frame it has just been sent again (a held frame) for the same
    without comparing its 3 MB."""
    frame.setflags(write=False)
    return frame


class MirrorSink(Protocol):
    """Where the mirror states of each VSYNC go (a :class:`~angvel.drivers.bench.light.BenchLight`)."""

    def vsync(self, t: float, states: list[MirrorState]) -> None:
        """The mirror states shown from the VSYNC at ``t`` (s)."""


@dataclass
class _Playing:
    video: DmdVideo
    first_tick: int
    ends: np.ndarray  # cumulative VSYNC counts per video frame
    flips: list[float]
    cached: tuple[int, np.ndarray] | None = None


class SimulatedVideoPort:
    """The HDMI link into the DLPC350 emulator: at every VSYNC the frame of the video being
    played (or a dark frame) goes to ``device.feed_video_frame``, and the mirror states that
    come back go to ``light`` (:meth:`MirrorSink.vsync`), which lights them with the beam."""

    def __init__(self, device: Any, clock: BenchClock, light: MirrorSink) -> None:
        self.device = device
        self.clock = clock
        self._light = light
        self._dark = _read_only(np.zeros((1140, 912, 3), dtype=np.uint8))
        self._playing: _Playing | None = None
        clock.set_tick_handler(self._on_vsync)

    def play(self, video: DmdVideo, first_tick: int) -> _Playing:
        """Show ``video`` from VSYNC ``first_tick`` on (its display schedule), then dark."""
        holds = np.array([h for _, h in video.display_schedule()], dtype=np.int64)
        self._playing = _Playing(video, first_tick, np.cumsum(holds), [])
        return self._playing

    def _frame_for(self, k: int) -> np.ndarray:
        p = self._playing
        if p is None or k < p.first_tick:
            return self._dark
        n = k - p.first_tick
        i = int(np.searchsorted(p.ends, n, side="right"))
        if i >= p.ends.size:
            self._playing = None
            return self._dark
        if p.cached is None or p.cached[0] != i:
            p.cached = (i, _read_only(p.video.video_frame(i)))
            p.flips.append(self.clock.tick_time(k))
        return p.cached[1]

    def _on_vsync(self, k: int, t: float) -> None:
        states: list[MirrorState] = self.device.feed_video_frame(self._frame_for(k))
        self._light.vsync(t, states)
