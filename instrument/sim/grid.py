"""The simulation grid: pixels of the DMD plane, and the one place where beam-frame
coordinates and image indices are converted.

Beam frame: x to the right, y up, origin on the beam axis at the grid centre, in px.
Image arrays: indexed ``[row, col]``, row 0 at the top.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from angvel.instrument.checks import integer, positive_float
from angvel.instrument.errors import ParameterError


@dataclass(frozen=True)
class Grid:
    """A ``width × height`` pixel grid centred on the beam axis.

    width, height: px (integers ≥ 2). pixel_pitch_um: µm per px, only used to report
    lengths in µm (paper: 7.637 µm, the DLP4500 mirror pitch).
    Raises ParameterError for sizes < 2 or a non-positive pitch.
    """

    width: int
    height: int
    pixel_pitch_um: float = 7.637

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = integer(f"grid.{name}", getattr(self, name))
            if v < 2:
                raise ParameterError(f"grid.{name} must be >= 2 px, got {v}")
            object.__setattr__(self, name, v)
        object.__setattr__(
            self, "pixel_pitch_um", positive_float("grid.pixel_pitch_um", self.pixel_pitch_um)
        )

    @property
    def half_width(self) -> float:
        """x of the outermost pixel centres, px."""
        return (self.width - 1) / 2.0

    @property
    def half_height(self) -> float:
        """y of the outermost pixel centres, px."""
        return (self.height - 1) / 2.0

    def pixel_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Beam-frame coordinates of the pixel centres: ``x`` (width,) and ``y`` (height,), px.

        ``y[0]`` is the top row (largest y).
        """
        x = np.arange(self.width, dtype=np.float64) - self.half_width
        y = self.half_height - np.arange(self.height, dtype=np.float64)
        return x, y

    def to_index(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fractional ``(row, col)`` image indices of beam-frame points ``(x, y)`` in px."""
        return self.half_height - np.asarray(y, dtype=np.float64), np.asarray(
            x, dtype=np.float64
        ) + self.half_width

    def to_beam_frame(self, row: np.ndarray, col: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Beam-frame ``(x, y)`` in px of fractional image indices ``(row, col)``."""
        return np.asarray(col, dtype=np.float64) - self.half_width, self.half_height - np.asarray(
            row, dtype=np.float64
        )

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """True where ``(x, y)`` lies within the span of pixel centres (where the field is defined)."""
        return (np.abs(x) <= self.half_width) & (np.abs(y) <= self.half_height)
