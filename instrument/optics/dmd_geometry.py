"""Where the beam frame lies on the DLP4500's diamond mirror array.

The DLP4500 has 912 columns × 1140 rows of 7.6 µm mirrors turned by 45° (a "diamond"
array): mirror centres sit on a lattice with a column spacing of 7.6·√2 ≈ 10.75 µm and a
row spacing of 7.6/√2 ≈ 5.37 µm, every other row shifted by half a column. A shape drawn in
native (row, col) indices is therefore squashed: a round disc needs twice as many rows as
columns. All drawing here is done in physical coordinates (µm), which makes that aspect
correction automatic and exact, including the half-column shift of alternate rows.

Coordinates: the beam frame is the simulator's (x right, y up, px, origin on the beam axis);
the array frame is (u, v) in µm from the centre of mirror (row 0, col 0), u to the right,
v downwards (row 0 at the top, as in image arrays).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from angvel.instrument.checks import finite_float, integer, positive_float

from angvel.instrument.optics.errors import DmdPatternError


@dataclass(frozen=True)
class DiamondArray:
    """The mirror array: ``columns`` × ``rows`` mirrors of side ``mirror_pitch_um`` (µm) on
    a diamond lattice; ``shifted_rows`` = 1 shifts odd rows (0 even rows) right by half a
    column. Defaults: the DLP4500 (912 × 1140, 7.6 µm). Raises ParameterError for bad values.
    """

    columns: int = 912
    rows: int = 1140
    mirror_pitch_um: float = 7.6
    shifted_rows: int = 1

    def __post_init__(self) -> None:
        for name in ("columns", "rows"):
            v = integer(name, getattr(self, name))
            if v < 2:
                raise DmdPatternError(f"{name} must be >= 2, got {v}")
            object.__setattr__(self, name, v)
        object.__setattr__(
            self, "mirror_pitch_um", positive_float("mirror_pitch_um", self.mirror_pitch_um)
        )
        if self.shifted_rows not in (0, 1):
            raise DmdPatternError(f"shifted_rows must be 0 or 1, got {self.shifted_rows!r}")

    @property
    def column_pitch_um(self) -> float:
        """Horizontal distance between mirrors of one row, µm (pitch·√2)."""
        return self.mirror_pitch_um * math.sqrt(2.0)

    @property
    def row_pitch_um(self) -> float:
        """Vertical distance between rows, µm (pitch/√2)."""
        return self.mirror_pitch_um / math.sqrt(2.0)

    @property
    def aspect(self) -> float:
        """Rows per column for the same physical length (2 for a diamond array)."""
        return self.column_pitch_um / self.row_pitch_um

    def row_shift(self, row: np.ndarray | int) -> np.ndarray:
        """Half-column offset (0 or 0.5) of each row."""
        return 0.5 * ((np.asarray(row) - self.shifted_rows + 2) % 2 == 0)

    def mirror_u_um(self, row: np.ndarray, col: np.ndarray) -> np.ndarray:
        """u (µm) of mirror centres (row, col)."""
        return (np.asarray(col, dtype=np.float64) + self.row_shift(row)) * self.column_pitch_um

    def mirror_v_um(self, row: np.ndarray) -> np.ndarray:
        """v (µm) of mirror centres in ``row``."""
        return np.asarray(row, dtype=np.float64) * self.row_pitch_um

    @property
    def u_span_um(self) -> tuple[float, float]:
        """Smallest and largest u of any mirror centre, µm."""
        return 0.0, (self.columns - 1 + 0.5) * self.column_pitch_um

    @property
    def v_span_um(self) -> tuple[float, float]:
        """Smallest and largest v of any mirror centre, µm."""
        return 0.0, (self.rows - 1) * self.row_pitch_um


@dataclass(frozen=True)
class DiscMask:
    """The mirrors turned on for one disc: a boolean ``mask`` whose element [0, 0] is mirror
    (row0, col0)."""

    row0: int
    col0: int
    mask: np.ndarray

    def paint(self, image: np.ndarray, value: bool = True) -> None:
        """Set the disc's mirrors in a full (rows, cols) boolean ``image``."""
        h, w = self.mask.shape
        view = image[self.row0 : self.row0 + h, self.col0 : self.col0 + w]
        view[self.mask] = value


@dataclass(frozen=True)
class BeamOnDmd:
    """How the simulator's beam frame is laid on the mirror array.

    array: the :class:`DiamondArray`; px_um: length of one beam-frame px, µm (the scene grid's
    ``pixel_pitch_um``; paper: 7.637 µm); axis_u_um, axis_v_um: where the beam axis falls, µm
    in the array frame (None: the centre of the array). Raises ParameterError for bad values.
    """

    array: DiamondArray = field(default_factory=DiamondArray)
    px_um: float = 7.637
    axis_u_um: float | None = None
    axis_v_um: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "px_um", positive_float("px_um", self.px_um))
        if self.axis_u_um is None:
            object.__setattr__(self, "axis_u_um", 0.5 * sum(self.array.u_span_um))
        if self.axis_v_um is None:
            object.__setattr__(self, "axis_v_um", 0.5 * sum(self.array.v_span_um))
        object.__setattr__(self, "axis_u_um", finite_float("axis_u_um", self.axis_u_um))
        object.__setattr__(self, "axis_v_um", finite_float("axis_v_um", self.axis_v_um))

    @property
    def axis_um(self) -> tuple[float, float]:
        """(u, v) of the beam axis on the array, µm (never None once constructed)."""
        assert self.axis_u_um is not None and self.axis_v_um is not None  # set in __post_init__
        return self.axis_u_um, self.axis_v_um

    # The one place where beam-frame px and array µm are converted.
    def to_array_um(self, x_px: np.ndarray, y_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Array-frame (u, v) in µm of beam-frame points (x, y) in px."""
        x = np.asarray(x_px, dtype=np.float64)
        y = np.asarray(y_px, dtype=np.float64)
        u0, v0 = self.axis_um
        return u0 + x * self.px_um, v0 - y * self.px_um

    def to_beam_px(self, u_um: np.ndarray, v_um: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Beam-frame (x, y) in px of array-frame points (u, v) in µm."""
        u = np.asarray(u_um, dtype=np.float64)
        v = np.asarray(v_um, dtype=np.float64)
        u0, v0 = self.axis_um
        return (u - u0) / self.px_um, (v0 - v) / self.px_um

    def mirror_beam_px(self, row: np.ndarray, col: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Beam-frame (x, y) in px of mirror centres (row, col)."""
        return self.to_beam_px(self.array.mirror_u_um(row, col), self.array.mirror_v_um(row))

    def disc_on_array(self, x_px: np.ndarray, y_px: np.ndarray, r_px: float) -> np.ndarray:
        """True where a disc of radius ``r_px`` centred at (x, y) px lies wholly within the
        span of mirror centres."""
        u, v = self.to_array_um(x_px, y_px)
        r = r_px * self.px_um
        (u0, u1), (v0, v1) = self.array.u_span_um, self.array.v_span_um
        return (u - r >= u0) & (u + r <= u1) & (v - r >= v0) & (v + r <= v1)

    def disc_mask(self, x_px: float, y_px: float, r_px: float) -> DiscMask:
        """The mirrors whose centres lie within ``r_px`` of (x, y) (px): a disc drawn on the
        DMD, round in physical space. The disc must be on the array (see
        :meth:`disc_on_array`); mirrors beyond the edges are simply not included."""
        a = self.array
        (u,), (v,) = self.to_array_um(np.array([x_px]), np.array([y_px]))
        r = float(r_px) * self.px_um
        row0 = max(0, math.floor((v - r) / a.row_pitch_um))
        row1 = min(a.rows - 1, math.ceil((v + r) / a.row_pitch_um))
        col0 = max(0, math.floor((u - r) / a.column_pitch_um) - 1)
        col1 = min(a.columns - 1, math.ceil((u + r) / a.column_pitch_um))
        rows = np.arange(row0, row1 + 1)[:, None]
        cols = np.arange(col0, col1 + 1)[None, :]
        du = a.mirror_u_um(rows, cols) - u
        dv = a.mirror_v_um(rows) - v
        return DiscMask(row0, col0, du * du + dv * dv <= r * r)
