"""The preview of one run (on the wizard's compute thread): a few binary frames of its video,
built by :func:`angvel.instrument.validate.run.plan_runs` as the run builds it, the scene's beam on
the mirrors, and the burst the noiseless simulation expects.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from angvel.instrument.sim.scene import Scene
from angvel.instrument.sim.simulator import Simulator
from angvel.instrument.validate.grid import ValidationGrid
from angvel.instrument.validate.run import ValidationInputError, ValidationSettings, plan_runs
from angvel.drivers.dmd.video import hold_video


@dataclass(frozen=True, eq=False)
class Preview:
    """One run's video as the preview page shows it: the binary frames ``frames`` (bool,
    mirror rows × columns) at indices ``frame_index`` of ``n_frames``, the simulated burst
    (relative power per frame), the scene's beam intensity at every mirror (peak 1, same
    shape as a frame), the point and the play-out time (s)."""

    point: Any
    n_frames: int
    frame_index: tuple[int, ...]
    frames: tuple[np.ndarray, ...]
    simulated: np.ndarray
    beam: np.ndarray
    duration_s: float


class SimulatorCache:
    """One noiseless simulator per scene, built on first use (its blurred field is the slow
    part, reused by every preview). Used from one worker thread."""

    def __init__(self) -> None:
        self._scene: Scene | None = None
        self._sim: Simulator | None = None

    def get(self, scene: Scene) -> Simulator:
        """The noiseless simulator of ``scene``."""
        if self._sim is None or self._scene is not scene:
            self._sim = Simulator(scene.with_detector(noise_std=0.0))
            self._scene = scene
        return self._sim


def preview_run(grid: ValidationGrid, index: int, scene: Scene, settings: ValidationSettings,
                simulators: SimulatorCache, n_shown: int = 4) -> Preview:
    """The video of run ``index`` of ``grid`` (``n_shown`` frames spread over the transit)
    and the burst the simulation says it should give. Raises ValidationInputError as
    plan_runs does."""
    points = grid.points
    if not 0 <= index < len(points):
        raise ValidationInputError(f"run {index} is not in the grid (0..{len(points) - 1})")
    point = points[index]
    one = ValidationGrid(grid.name, grid.R, grid.phi, (point.D,), (point.omega,))
    video = plan_runs(one, scene, settings, make_video=hold_video)[0].video
    n = video.n_binary_frames
    shown = tuple(sorted({int(round(k)) for k in np.linspace(0, n - 1, n_shown)}))
    frames = tuple(video.binary_frame(k) for k in shown)
    simulated = simulators.get(scene).transit(point.trajectory(), noise=False).power
    placement = video.rendered.placement
    rows = np.arange(placement.array.rows)[:, None]
    cols = np.arange(placement.array.columns)[None, :]
    x, y = np.broadcast_arrays(*placement.mirror_beam_px(rows, cols))
    beam = scene.beam.intensity(x, y)
    beam = beam / (float(beam.max()) or 1.0)
    return Preview(point, n, shown, frames, simulated, beam, video.duration_s)
