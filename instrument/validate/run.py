"""The DMD validation experiment of paper Sec. 3 on any rig.

For every (D, Ω) of a :class:`~angvel.instrument.validate.grid.ValidationGrid`:

1. render the disc's transit as a DMD video (one binary frame per sample at the scene's fs,
   angular step Ω/fs; ``angvel.drivers.dmd.video``),
2. upload it to the DMD, play it on the video port while the DAQ records,
3. low-pass and average the middle of each frame (:mod:`~angvel.instrument.validate.averaging`):
   the *measured* burst, one value per frame,
4. simulate the same trajectory in the scene (``angvel.instrument.sim``, noiseless): the *simulated*
   burst, one value per sample,
5. compare them with the normalized maximum cross-correlation of Eq. 2
   (:func:`~angvel.instrument.validate.xcorr.normalized_max_xcorr`).

The hologram (the ±l petal beam of the scene, or a deliberately different l) is shown once
before the first run. The result is each run's correlation, their mean ± std, and pass/fail
of the mean against the paper's threshold 0.90. Every video is built and checked by
:func:`plan_runs` before any device is touched: a trajectory that leaves the DMD, an Ω too
fast for fs (< 25 samples), an empty grid, or frame and DAQ rates the averaging cannot use
raise :class:`ValidationInputError`.

The rig comes in through :class:`~angvel.instrument.validate.rig.ValidationRig`; only pure modules of
``drivers`` (video rendering, hologram design) are imported here, no device class.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from angvel.instrument.errors import AngvelError, ParameterError
from angvel.instrument.sim.scene import Scene
from angvel.instrument.sim.simulator import Simulator
from angvel.instrument.validate.averaging import FrameAveraging
from angvel.instrument.validate.grid import ValidationGrid, ValidationPoint
from angvel.instrument.validate.rig import VIRTUAL_FRAME_RATE_HZ, AcquisitionSettings, ValidationRig
from angvel.instrument.validate.xcorr import normalized_max_xcorr

from angvel.instrument.optics.dmd_geometry import BeamOnDmd
from angvel.instrument.optics.dmd_render import DiscTransit
from angvel.instrument.optics.carrier import BlazedCarrier
from angvel.instrument.optics.fields import InputBeam
from angvel.instrument.optics.hologram import Hologram, petal_hologram
from angvel.instrument.optics.slm_models import SLMModel

#: Builds a DMD's video of a rendered transit held at a frame rate (Hz) on a placement.
VideoMaker = Callable[[DiscTransit, float, "BeamOnDmd | None"], Any]

#: The paper's pass threshold on the mean correlation (Sec. 3.2).
PAPER_THRESHOLD = 0.90


class ValidationInputError(ParameterError):
    """A validation cannot be run as asked; raised before anything is sent to a device."""


@dataclass(frozen=True)
class HologramDesign:
    """The hologram the SLM shows: l (None: the scene's beam l; set it to show a deliberately
    wrong one), target waist at the SLM ``w0_um`` (µm), Gaussian ``input_waist_um`` it is
    designed for (µm), blazed carrier ``carrier_period_px`` (SLM px) at ``carrier_angle_deg``."""

    l: int | None = None
    w0_um: float = 1000.0
    input_waist_um: float = 2500.0
    carrier_period_px: float = 8.0
    carrier_angle_deg: float = 0.0

    def make(self, scene: Scene, panel: SLMModel) -> Hologram:
        """The petal hologram for ``panel``; l and the relative phase α from the scene's beam
        unless ``l`` is set."""
        beam = scene.beam
        l = self.l if self.l is not None else getattr(beam, "l", None)
        if l is None:
            raise ValidationInputError(f"scene {scene.name!r} has no LG beam; give HologramDesign.l")
        return petal_hologram(
            l,
            self.w0_um,
            panel,
            input_beam=InputBeam(self.input_waist_um),
            relative_phase=float(getattr(beam, "phase", 0.0)),
            carrier=BlazedCarrier(self.carrier_period_px, math.radians(self.carrier_angle_deg)),
        )


@dataclass(frozen=True)
class ValidationSettings:
    """How the runs are made.

    frame_rate_hz: binary DMD frames per second (HOLD playback; 60 = one VSYNC per frame on
    the virtual bench, 0.225 = the paper); acquisition: DAQ rate, range and dark time;
    averaging: None = the paper's recipe scaled to the frame rate; hologram; threshold on
    the mean correlation; disc_radius_px: None = the scene's particle radius.
    """

    frame_rate_hz: float = VIRTUAL_FRAME_RATE_HZ
    acquisition: AcquisitionSettings = field(default_factory=AcquisitionSettings)
    averaging: FrameAveraging | None = None
    hologram: HologramDesign = field(default_factory=HologramDesign)
    threshold: float = PAPER_THRESHOLD
    disc_radius_px: float | None = None

    @property
    def frame_averaging(self) -> FrameAveraging:
        """The averaging in force."""
        return self.averaging or FrameAveraging.for_frame_rate(self.frame_rate_hz)



@dataclass(frozen=True, eq=False)
class PlannedRun:
    """A run ready to go: its point and checked video."""

    point: ValidationPoint
    video: Any


@dataclass(frozen=True, eq=False)
class RunResult:
    """One run: its point, frames, the measured (V, background subtracted) and simulated
    (px² × relative intensity) bursts, Eq. 2's correlation, and samples the DAQ lost."""

    point: ValidationPoint
    n_frames: int
    measured: np.ndarray
    simulated: np.ndarray
    correlation: float
    lost_samples: int

    def describe(self, threshold: float) -> dict:
        """The run for report.json."""
        return {
            **self.point.describe(),
            "n_frames": self.n_frames,
            "correlation": self.correlation,
            "passed": bool(self.correlation >= threshold),
            "lost_samples": self.lost_samples,
        }


@dataclass(frozen=True, eq=False)
class ValidationResult:
    """All runs, their mean ± std correlation, the threshold and the verdict on the mean."""

    grid: ValidationGrid
    runs: tuple[RunResult, ...]
    threshold: float
    settings: ValidationSettings
    rig: dict
    hologram: dict
    elapsed_s: float

    @property
    def correlations(self) -> np.ndarray:
        """Eq. 2 of each run."""
        return np.array([r.correlation for r in self.runs])

    @property
    def mean(self) -> float:
        """Mean correlation."""
        return float(self.correlations.mean())

    @property
    def std(self) -> float:
        """Standard deviation of the correlations (population, ddof = 0)."""
        return float(self.correlations.std())

    @property
    def passed(self) -> bool:
        """True if the mean correlation reaches the threshold (the paper's criterion)."""
        return self.mean >= self.threshold


def _placement(scene: Scene) -> BeamOnDmd:
    return BeamOnDmd(px_um=scene.grid.pixel_pitch_um)


def plan_runs(
    grid: ValidationGrid, scene: Scene, settings: ValidationSettings, placement: BeamOnDmd | None = None,
    *, make_video: VideoMaker,
) -> list[PlannedRun]:
    """Build and check every run's video before anything is sent.

    make_video(transit, frame_rate_hz, placement): the DMD's own video format for a rendered
    transit held at ``settings.frame_rate_hz`` (a rig's :meth:`ValidationRig.make_video`, or
    :func:`angvel.drivers.dmd.video.hold_video` before a rig is open): the science here never
    builds a device's pattern sequence itself.

    Raises ValidationInputError naming the run for a trajectory that leaves the DMD, a transit
    with too few samples (Ω too fast for the scene's fs), too many frames, or averaging that
    cannot work at the DAQ rate.
    """
    if len(grid) == 0:
        raise ValidationInputError(f"grid {grid.name!r} has no runs")
    try:
        settings.frame_averaging.check(settings.acquisition.rate_hz)
    except AngvelError as exc:
        raise ValidationInputError(f"cannot average frames: {exc}") from exc
    placement = placement or _placement(scene)
    radius = settings.disc_radius_px or scene.particle.radius
    planned = []
    for point in grid.points:
        transit = DiscTransit(point.trajectory(), radius, scene.fs, scene.grid)
        try:
            video = make_video(transit, settings.frame_rate_hz, placement)
        except AngvelError as exc:
            raise ValidationInputError(
                f"run D = {point.D:g} px, Ω = {point.omega:g} rad/s (R = {point.R:g} px, φ = {point.phi:g} rad): {exc}"
            ) from exc
        planned.append(PlannedRun(point, video))
    return planned


def run_validation(
    rig: ValidationRig,
    grid: ValidationGrid,
    scene: Scene,
    settings: ValidationSettings | None = None,
    progress: Callable[[int, int, RunResult], None] | None = None,
) -> ValidationResult:
    """Run the validation of ``grid`` on ``rig`` (module docstring); ``scene`` is what the
    simulation assumes (its detector noise is ignored). ``progress(i, n, result)`` after each
    run. Raises ValidationInputError (before any device call), device errors as they come.
    """
    settings = settings or ValidationSettings()
    start = time.perf_counter()
    plan = plan_runs(grid, scene, settings, make_video=rig.make_video)
    hologram = settings.hologram.make(scene, rig.panel)
    simulator = Simulator(scene.with_detector(noise_std=0.0))
    averaging = settings.frame_averaging
    rig.show_hologram(hologram)
    results = []
    for i, run in enumerate(plan):
        rig.upload(run.video)
        recording = rig.record(run.video, settings.acquisition)
        measured, _ = averaging.frame_values(recording)
        simulated = simulator.transit(run.point.trajectory(), noise=False).power
        if simulated.size != measured.size:
            raise ValidationInputError(
                f"run D = {run.point.D:g}, Ω = {run.point.omega:g}: {measured.size} frames but "
                f"{simulated.size} simulated samples (video fs and scene fs differ?)"
            )
        result = RunResult(
            run.point,
            run.video.n_binary_frames,
            measured,
            simulated,
            normalized_max_xcorr(measured, simulated),
            recording.lost_samples,
        )
        results.append(result)
        if progress is not None:
            progress(i, len(plan), result)
    return ValidationResult(
        grid,
        tuple(results),
        settings.threshold,
        settings,
        rig.describe(),
        {k: str(v) for k, v in hologram.describe().items()},
        time.perf_counter() - start,
    )
