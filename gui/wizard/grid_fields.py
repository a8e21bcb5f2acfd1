"""The grid page's fields as a :class:`~angvel.instrument.validate.grid.ValidationGrid`, the run
settings ``angvel validate`` would use, and the live check of both by
:func:`angvel.instrument.validate.run.plan_runs` (on the wizard's compute thread).
"""

from __future__ import annotations

from dataclasses import dataclass

from angvel.instrument.errors import AngvelError
from angvel.instrument.sim.scene import Scene
from angvel.instrument.validate.grid import ValidationGrid, parse_grid
from angvel.instrument.validate.rig import AcquisitionSettings
from angvel.instrument.validate.run import (
    PAPER_THRESHOLD,
    VIRTUAL_FRAME_RATE_HZ,
    HologramDesign,
    ValidationSettings,
    plan_runs,
)
from angvel.drivers.dmd.video import hold_video

#: The DAQ rate the paper scene is sampled at, Hz.
DEFAULT_DAQ_RATE_HZ = 100_000.0


@dataclass(frozen=True)
class RangeSpec:
    """A range of the grid page: ``count`` values evenly from ``lo`` to ``hi`` (one value: lo)."""

    lo: float
    hi: float
    count: int

    def spec(self) -> str:
        """The range in :func:`angvel.instrument.validate.grid.parse_grid`'s syntax."""
        if self.count == 1:
            return f"{self.lo:.12g}"
        return f"{self.lo:.12g}:{self.hi:.12g}:{self.count}"

    @classmethod
    def of(cls, values: tuple[float, ...]) -> "RangeSpec":
        """The range that makes ``values`` (evenly spaced, as the paper grid's)."""
        return cls(float(values[0]), float(values[-1]), len(values))


@dataclass(frozen=True)
class GridFields:
    """The grid page's fields: R (px), φ (rad), the D (px) and Ω (rad/s) ranges, the DMD
    frame rate (Hz) and the DAQ rate (Hz)."""

    R: float
    phi: float
    D: RangeSpec
    omega: RangeSpec
    frame_rate_hz: float = VIRTUAL_FRAME_RATE_HZ
    daq_rate_hz: float = DEFAULT_DAQ_RATE_HZ

    def grid(self) -> ValidationGrid:
        """The grid these fields make; the paper's own grid when they equal it (so the
        report names it "paper"). Raises GridError for an empty or malformed range."""
        paper = ValidationGrid.paper()
        if (self.R, self.phi, self.D, self.omega) == (paper.R, paper.phi, RangeSpec.of(paper.D), RangeSpec.of(paper.omega)):
            return paper
        return parse_grid(f"R={self.R:.12g},phi={self.phi:.12g},D={self.D.spec()},omega={self.omega.spec()}")

    @classmethod
    def paper(cls, frame_rate_hz: float = VIRTUAL_FRAME_RATE_HZ) -> "GridFields":
        """The fields of the paper's grid (the preset button)."""
        g = ValidationGrid.paper()
        return cls(g.R, g.phi, RangeSpec.of(g.D), RangeSpec.of(g.omega), frame_rate_hz)


def validation_settings(frame_rate_hz: float, daq_rate_hz: float, range_v: float = 5.0,
                        hologram_l: int | None = None, threshold: float = PAPER_THRESHOLD) -> ValidationSettings:
    """The settings ``angvel validate`` uses for these rates (dark time 3 frames, ≥ 0.1 s);
    ``hologram_l`` None shows the scene's l. Rates in Hz, range in V."""
    return ValidationSettings(
        frame_rate_hz=frame_rate_hz,
        acquisition=AcquisitionSettings(rate_hz=daq_rate_hz, range_v=range_v, dark_s=max(0.1, 3.0 / frame_rate_hz)),
        hologram=HologramDesign(l=hologram_l),
        threshold=threshold,
    )


@dataclass(frozen=True, eq=False)
class GridCheck:
    """The live check of the grid page: the grid and the number of video frames of every
    run when it can be run, else ``message`` (the error of plan_runs or the grid)."""

    grid: ValidationGrid | None
    frames: tuple[int, ...] = ()
    message: str = ""

    @property
    def ok(self) -> bool:
        """True when every run was planned."""
        return self.grid is not None and not self.message


def check_grid(fields: GridFields, scene: Scene, settings: ValidationSettings) -> GridCheck:
    """Build the grid and plan every run with :func:`plan_runs` (its own checks: empty grid,
    Ω too fast for fs, trajectory off the DMD, rates the averaging cannot use). Never raises
    for bad input: the message says what is wrong."""
    try:
        grid = fields.grid()
        plan = plan_runs(grid, scene, settings, make_video=hold_video)
    except AngvelError as exc:
        return GridCheck(None, (), str(exc))
    return GridCheck(grid, tuple(p.video.n_binary_frames for p in plan))
