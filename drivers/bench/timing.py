"""When things happen on a DMD: the video port's rate, the DLPC350's latency, and the one
function that turns the video frames' send times into binary frame times."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from angvel.drivers.dmd.video import DmdVideo, PlaybackMode

#: Video-port frame rate of the LightCrafter 4500, Hz.
VSYNC_HZ = 60.0
#: VSYNCs between a video frame reaching the DLPC350 and its patterns on the mirrors (UG Fig. 4-4).
DMD_LATENCY_VSYNCS = 1
#: Mirror side of the DLP4500, µm.
MIRROR_PITCH_UM = 7.6


@dataclass(frozen=True, eq=False)
class FrameTiming:
    """When each binary frame of a video is on the mirrors, on the caller's time origin.

    start_s: one start per binary frame, s; duration_s: how long each binary frame stays, s;
    mirrors_on_s: when the first frame's patterns reach the mirrors, s; end_s: when the last
    video frame's hold ends, s.
    """

    start_s: np.ndarray
    duration_s: float
    mirrors_on_s: float
    end_s: float


def frame_timing(video: DmdVideo, sent_vsyncs: np.ndarray, vsync_s: float) -> FrameTiming:
    """Binary frame times of ``video`` from when its video frames were sent to the DLPC350.

    sent_vsyncs: for each video frame, the VSYNC (counted in VSYNC periods from the caller's
    time origin; need not be whole) at which the video port sent it; vsync_s: the VSYNC
    period, s. The patterns reach the mirrors :data:`DMD_LATENCY_VSYNCS` later. In
    ``VSYNC_24`` mode the binary frames of one video frame follow each other at the
    sequence's period; otherwise each binary frame is one video frame held for its VSYNCs.
    The virtual bench (scheduled VSYNCs) and the hardware rig (measured flip times) both
    use this, so both report frame times the same way.
    """
    on = np.asarray(sent_vsyncs, dtype=np.float64) + DMD_LATENCY_VSYNCS
    pb = video.playback
    per = pb.binary_per_video_frame
    k = np.arange(video.n_binary_frames)
    if pb.mode is PlaybackMode.VSYNC_24:
        duration = video.sequence.timing.period_us * 1e-6
        starts = on[k // per] * vsync_s + (k % per) * duration
    else:
        duration = pb.vsyncs_per_video_frame * vsync_s
        starts = on[k] * vsync_s
    end = float((on[-1] + pb.vsyncs_per_video_frame) * vsync_s)
    return FrameTiming(starts, duration, float(on[0] * vsync_s), end)
