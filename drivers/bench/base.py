"""What a validation rig is, as device-facing types: how its DAQ records a video
(:class:`AcquisitionSettings`), what it records (:class:`Recording`) and what the validation
drives (:class:`ValidationRig`). Data and a protocol only — no device code — so the validation
(:mod:`angvel.instrument.validate`) may import it as the rigs' base, as it imports a device
kind's ``base``; the rigs that implement it are :class:`angvel.drivers.bench.VirtualBench` and
:class:`angvel.drivers.bench.HardwareRig`, composed from a rig file by
:func:`angvel.drivers.compose.build_rig`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

__all__ = ["AcquisitionSettings", "Recording", "ValidationRig"]


@dataclass(frozen=True)
class AcquisitionSettings:
    """How the DAQ records a video: ``rate_hz`` (Hz), input range ±``range_v`` (V), channel,
    and ``dark_s``: seconds of dark mirrors recorded before and after the video (for the
    background)."""

    rate_hz: float = 100_000.0
    range_v: float = 5.0
    channel: int = 0
    dark_s: float = 0.1


@dataclass(frozen=True, eq=False)
class Recording:
    """The DAQ's samples while a video played.

    samples: float64 V, sample 0 at the start of the acquisition; fs_hz; frame_start_s: when
    binary frame k appeared on the mirrors, s after sample 0 (one per binary frame);
    frame_duration_s: how long each binary frame stays; dark_before_s / dark_after_s:
    (start, stop) in s of stretches with every mirror off; lost_samples: samples the DAQ lost
    (0 on a healthy link).
    """

    samples: np.ndarray
    fs_hz: float
    frame_start_s: np.ndarray
    frame_duration_s: float
    dark_before_s: tuple[float, float]
    dark_after_s: tuple[float, float]
    lost_samples: int = 0


class ValidationRig(Protocol):
    """A rig the validation can drive, its devices open (see :mod:`angvel.drivers.bench`)."""

    name: str

    @property
    def panel(self) -> Any:
        """The :class:`angvel.instrument.optics.slm_models.SLMModel` holograms must be designed for."""

    def show_hologram(self, hologram: Any) -> None:
        """Show a :class:`angvel.instrument.optics.hologram.Hologram` on the SLM (and wait for it)."""

    def make_video(self, transit: Any, frame_rate_hz: float, placement: Any = None) -> Any:
        """This rig's DMD video of a rendered :class:`angvel.instrument.optics.dmd_render.DiscTransit`,
        each binary frame held 1/``frame_rate_hz`` s, on a ``placement`` (a
        :class:`angvel.instrument.optics.dmd_geometry.BeamOnDmd`, None: the default)."""

    def upload(self, video: Any) -> Any:
        """Configure, validate and start a :class:`angvel.drivers.dmd.video.DmdVideo` on the DMD."""

    def record(self, video: Any, acquisition: AcquisitionSettings) -> Recording:
        """Play the uploaded video on the video port while the DAQ records; return it."""

    def describe(self) -> dict:
        """What the rig is (devices, imperfections) as a plain dict for the report."""

    def close(self) -> None:
        """Release every device."""
