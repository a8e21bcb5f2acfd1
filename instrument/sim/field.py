"""The blurred field (g * I) on the scene grid, its sampling along trajectories, and its cache.

Building the field is the expensive step (an FFT convolution); sampling it is cheap. The
field is built once per (beam, particle, grid) and reused through a :class:`FieldCache`
owned by whoever simulates (no module-level state).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from angvel.instrument.errors import ParameterError
from angvel.instrument.sim.beams import Beam
from angvel.instrument.sim.grid import Grid
from angvel.instrument.sim.particle import Particle, blur_by_disc, disc_kernel


@dataclass(frozen=True, eq=False)
class BlurredField:
    """The particle-blurred intensity on the pixel centres of ``grid``.

    values: (height, width) array, px² × relative intensity (the power a particle centred
    on that pixel returns, for a beam of peak intensity 1). Sampling between pixel centres is
    bilinear; with ``snap=True`` the particle centre is rounded to the nearest pixel, as a
    disc drawn on a DMD moves.
    """

    grid: Grid
    values: np.ndarray
    beam: Beam
    particle: Particle

    def __post_init__(self) -> None:
        self.values.setflags(write=False)
        object.__setattr__(self, "_peak", float(self.values.max()))

    @property
    def peak(self) -> float:
        """Largest value of the field on the grid, px²."""
        return self._peak  # type: ignore[attr-defined]

    def sample(
        self, x: np.ndarray, y: np.ndarray, snap: bool = False, check: bool = True
    ) -> np.ndarray:
        """Field at beam-frame points ``(x, y)`` (px), which must lie on the grid.

        ``check=False`` skips the bounds check for callers that generate on-grid points
        themselves. Raises ParameterError for points off the grid (beyond a 1e-6 px rounding
        allowance) or non-finite coordinates.
        """
        g = self.grid
        row, col = g.to_index(x, y)
        tol = 1e-6
        if check and row.size and not (
            np.isfinite(row).all()
            and np.isfinite(col).all()
            and row.min() >= -tol
            and row.max() <= g.height - 1 + tol
            and col.min() >= -tol
            and col.max() <= g.width - 1 + tol
        ):
            raise ParameterError("field sampled at points off the grid or at non-finite coordinates")
        if snap:
            i = np.clip(np.rint(row), 0, g.height - 1).astype(np.intp)
            j = np.clip(np.rint(col), 0, g.width - 1).astype(np.intp)
            return self.values[i, j]
        # mode="nearest" only matters within the rounding allowance at the grid's rim.
        return ndimage.map_coordinates(
            self.values, (row, col), order=1, prefilter=False, mode="nearest"
        )


def build_field(beam: Beam, particle: Particle, grid: Grid) -> BlurredField:
    """Evaluate ``beam`` on ``grid`` and blur it with ``particle``'s disc (Eq. 1)."""
    x, y = grid.pixel_centres()
    intensity = beam.intensity(x[np.newaxis, :], y[:, np.newaxis])
    kernel = disc_kernel(particle.radius, particle.kernel)
    return BlurredField(grid, blur_by_disc(intensity, kernel), beam, particle)


class FieldCache:
    """A small LRU cache of blurred fields keyed by (beam, particle, grid).

    maxsize: number of fields kept (each paper-scene field is ≈ 25 MB with its coefficients).
    """

    def __init__(self, maxsize: int = 4) -> None:
        if maxsize < 1:
            raise ParameterError(f"FieldCache maxsize must be >= 1, got {maxsize}")
        self.maxsize = maxsize
        self._fields: OrderedDict[tuple, BlurredField] = OrderedDict()
        self.builds = 0

    def get(self, beam: Beam, particle: Particle, grid: Grid) -> BlurredField:
        """The field for this beam, particle and grid, built on first use."""
        key = (beam.cache_key(), particle.cache_key(), grid)
        found = self._fields.get(key)
        if found is not None:
            self._fields.move_to_end(key)
            return found
        fld = build_field(beam, particle, grid)
        self.builds += 1
        self._fields[key] = fld
        if len(self._fields) > self.maxsize:
            self._fields.popitem(last=False)
        return fld
