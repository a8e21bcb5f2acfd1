"""Rendering a particle transit as DMD frames (paper Sec. 3.1).

The validation videos show a small disc of radius r moving on a circular arc (R, D, φ); one
frame stands for one sample of the photodetector at fs, so the disc advances by the angle
Ω/fs from one frame to the next (the paper prints this spacing as f_s/Ω, which is not an
angle; Ω/fs is). The transit is sampled exactly as the simulator samples it — from the
moment the disc centre enters the scene grid until it leaves, one sample per 1/fs — so
frame k of the video and sample k of a simulated burst describe the same disc position.

Every frame is checked before anything is drawn: the disc must stay on the mirror array, and
the transit must have enough samples to be resolved.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from angvel.instrument.checks import integer, positive_float
from angvel.instrument.sim.grid import Grid
from angvel.instrument.sim.trajectory import ArcTrajectory, GridPass

from angvel.instrument.optics.errors import DmdPatternError, DmdVideoError
from angvel.instrument.optics.dmd_geometry import BeamOnDmd, DiscMask

#: Fewest samples a transit may have: below this the burst's shape is not resolved.
MIN_TRANSIT_SAMPLES = 25
#: Most binary frames one video may have (memory and play-out time stay bounded).
MAX_VIDEO_FRAMES = 24_000


@dataclass(frozen=True)
class DiscTransit:
    """A disc crossing the scene on an arc, as a DMD video should show it.

    trajectory: the arc (R, D, φ in px, rad; Ω in rad/s); disc_radius_px: r, px; fs_hz: the
    sample rate the frames stand for, Hz (one frame per sample, angular step Ω/fs);
    grid: the scene grid whose crossing is the transit (its ``pixel_pitch_um`` is the size
    of one px); min_samples / max_frames: the fewest samples accepted and the most frames
    rendered. Raises ParameterError for bad values.
    """

    trajectory: ArcTrajectory
    disc_radius_px: float
    fs_hz: float
    grid: Grid
    min_samples: int = MIN_TRANSIT_SAMPLES
    max_frames: int = MAX_VIDEO_FRAMES

    def __post_init__(self) -> None:
        if not isinstance(self.trajectory, ArcTrajectory):
            raise DmdPatternError(f"trajectory must be an ArcTrajectory, got {self.trajectory!r}")
        if not isinstance(self.grid, Grid):
            raise DmdPatternError(f"grid must be an angvel.instrument.sim.grid.Grid, got {self.grid!r}")
        object.__setattr__(
            self, "disc_radius_px", positive_float("disc_radius_px", self.disc_radius_px)
        )
        object.__setattr__(self, "fs_hz", positive_float("fs_hz", self.fs_hz))
        for name in ("min_samples", "max_frames"):
            v = integer(name, getattr(self, name))
            if v < 1:
                raise DmdPatternError(f"{name} must be >= 1, got {v}")
            object.__setattr__(self, name, v)

    @property
    def angular_step_rad(self) -> float:
        """Angle the disc advances between frames, rad (Ω/fs, signed)."""
        return self.trajectory.omega / self.fs_hz


@dataclass(frozen=True, eq=False)
class RenderedTransit:
    """The disc of every frame of a transit.

    transit; placement: how the beam frame lies on the array; grid_pass: the pass sampled;
    times_s: sample times after entry, s; x_px, y_px: disc centre per frame, beam frame;
    discs: the mirrors lit in each frame.
    """

    transit: DiscTransit
    placement: BeamOnDmd
    grid_pass: GridPass
    times_s: np.ndarray
    x_px: np.ndarray
    y_px: np.ndarray
    discs: tuple[DiscMask, ...] = field(repr=False)

    @property
    def n_frames(self) -> int:
        """Number of binary frames = samples of the transit."""
        return len(self.discs)

    def binary_frame(self, k: int) -> np.ndarray:
        """Frame ``k`` as a full (rows, cols) bool mirror image."""
        a = self.placement.array
        img = np.zeros((a.rows, a.columns), dtype=bool)
        self.discs[k].paint(img)
        return img


def transit_times(transit: DiscTransit) -> tuple[GridPass, np.ndarray]:
    """The pass over the scene grid and its sample times (s), sampled like the simulator:
    the entry sample and every 1/fs after it while the disc centre is on the grid.

    Raises DmdVideoError if the arc never reaches the grid, if the transit has fewer than
    ``min_samples`` samples (Ω too fast for fs), or more than ``max_frames``.
    """
    traj, fs = transit.trajectory, transit.fs_hz
    gp = traj.grid_pass(transit.grid)
    if gp is None:
        raise DmdVideoError(
            f"trajectory {traj.describe()} never crosses the {transit.grid.width} × "
            f"{transit.grid.height} px grid"
        )
    n = math.floor(gp.duration * fs * (1 + 1e-12)) + 1
    if n < transit.min_samples:
        raise DmdVideoError(
            f"Ω = {traj.omega:g} rad/s is too fast to sample at fs = {fs:g} Hz: the transit "
            f"({gp.duration:.3g} s, angular step Ω/fs = {abs(traj.omega) / fs:.3g} rad) has only "
            f"{n} samples, fewer than {transit.min_samples}"
        )
    if n > transit.max_frames:
        raise DmdVideoError(
            f"the transit needs {n} frames (duration {gp.duration:.3g} s at fs = {fs:g} Hz, "
            f"Ω = {traj.omega:g} rad/s), more than max_frames = {transit.max_frames}"
        )
    t = np.arange(n, dtype=np.float64) / fs
    if not gp.full_orbit:
        t[-1] = min(t[-1], gp.duration)
    return gp, t


def render_transit(transit: DiscTransit, placement: BeamOnDmd | None = None) -> RenderedTransit:
    """Disc positions and lit mirrors for every sample of ``transit``.

    placement: where the beam frame lies on the DMD (default: beam axis at the array centre,
    one px = the grid's ``pixel_pitch_um``). Raises DmdVideoError if any frame's disc would
    leave the mirror array (naming the first such frame, time and position), or as
    :func:`transit_times` does — all before anything is drawn.
    """
    if placement is None:
        placement = BeamOnDmd(px_um=transit.grid.pixel_pitch_um)
    gp, t = transit_times(transit)
    x, y = transit.trajectory.positions(gp, t)
    r = transit.disc_radius_px
    inside = placement.disc_on_array(x, y, r)
    if not np.all(inside):
        k = int(np.argmin(inside))
        a = placement.array
        w_px = (a.u_span_um[1] - a.u_span_um[0]) / placement.px_um
        h_px = (a.v_span_um[1] - a.v_span_um[0]) / placement.px_um
        raise DmdVideoError(
            f"trajectory {transit.trajectory.describe()} leaves the DMD: at frame {k} "
            f"(t = {t[k]:.6g} s) the disc of radius {r:g} px is centred at "
            f"({x[k]:.1f}, {y[k]:.1f}) px, beyond the {w_px:.0f} × {h_px:.0f} px mirror array "
            f"({int(np.count_nonzero(~inside))} of {len(t)} frames are off the array)"
        )
    discs = tuple(placement.disc_mask(float(xk), float(yk), r) for xk, yk in zip(x, y, strict=True))
    return RenderedTransit(transit, placement, gp, t, x, y, discs)
