"""What a validation run needs from a rig (data only).

A *rig* is the SLM, the DMD with its video port, and the DAQ behind the photodetector. The
validation (:mod:`angvel.instrument.validate.run`) talks to any rig through :class:`ValidationRig`;
the concrete rigs — the virtual bench and the hardware rig — are built from the one rig
configuration (:class:`angvel.instrument.acquire.rig.RigConfig`, the same file ``angvel measure``
and ``angvel daemon`` read; its ``[slm]``, ``[dmd]`` and ``[display]`` sections are the
validation's) by :func:`angvel.drivers.bench.build_rig`, so ``instrument`` never imports a device
class. :class:`RigConfig`, :func:`load_rig`, :func:`rig_from_dict` and :class:`RigConfigError`
are that module's, named here for the validation's callers.

On the virtual bench (``dmd.kind = "simulated"``) the light the validation measures exists only
in the simulation, so the DAQ that records it is always the bench's photodetector: ``[daq]``
with ``driver = "bench"`` sets its range, while a ``sim-serial`` ``[daq]`` (the live path's
simulated flow) leaves it at :data:`BENCH_RANGE_V` (:func:`validation_range_v`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from angvel.instrument.acquire.errors import RigConfigError
from angvel.instrument.acquire.rig import BENCH_DRIVER, RigConfig, load_rig, rig_from_dict

__all__ = [
    "BENCH_RANGE_V",
    "AcquisitionSettings",
    "Recording",
    "RigConfig",
    "RigConfigError",
    "ValidationRig",
    "check_validation_rig",
    "load_rig",
    "rig_from_dict",
    "validation_range_v",
]

#: Input range of the bench's photodetector DAQ in a validation on the virtual bench unless
#: ``[daq]`` is the bench DAQ itself, ±V.
BENCH_RANGE_V = 5.0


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
    """A rig the validation can drive (see :mod:`angvel.drivers.bench`)."""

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


def check_validation_rig(config: RigConfig) -> None:
    """Raise RigConfigError, naming the missing section, if ``config`` lacks a device a
    validation run drives (an SLM, a DMD, its video port)."""
    where = f"rig file {config.source!r}" if config.source else f"rig {config.name!r}"
    for table in ("dmd", "slm", "display"):
        if getattr(config, table) is None:
            raise RigConfigError(
                f"{where} has no [{table}] section: a validation run needs an SLM, a DMD and its video port; "
                "for the virtual bench add [dmd] kind = 'simulated' (docs/rigs/virtual-bench.toml), for a lab "
                "rig see docs/rigs/paper-lab.toml"
            )


def validation_range_v(config: RigConfig) -> float:
    """The DAQ input range a validation on ``config`` records with, ±V (module docstring)."""
    if config.is_virtual and config.daq.driver != BENCH_DRIVER:
        return BENCH_RANGE_V
    return config.daq.range_v
