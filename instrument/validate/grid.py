"""The (D, Ω) grid of validation runs (paper Sec. 3.2).

The paper ran 47 experiments with R = 1200 px, φ = 0, D over 1150–1305 px (10 values) and
Ω over 223–655 rad/s (7 values); which 47 of the 70 combinations is not said, so
:meth:`ValidationGrid.paper` is all 70 (evenly spaced values, the paper gives only the ends
and the counts). A grid can also be written as a spec string::

    R=1200,phi=0,D=1150:1305:10,omega=223:655:7      # lo:hi:count, or one value
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from angvel.instrument.errors import ParameterError
from angvel.instrument.sim.trajectory import ArcTrajectory


class GridError(ParameterError):
    """A validation grid is empty or malformed; the message names the key and value."""


@dataclass(frozen=True)
class ValidationPoint:
    """One run: orbit radius R (px), centre (D px, φ rad), angular velocity Ω (rad/s)."""

    R: float
    D: float
    phi: float
    omega: float

    def trajectory(self) -> ArcTrajectory:
        """The arc the disc follows."""
        return ArcTrajectory(R=self.R, D=self.D, phi=self.phi, omega=self.omega)

    def describe(self) -> dict:
        """The point as a plain dict."""
        return {"R": self.R, "D": self.D, "phi": self.phi, "omega": self.omega}


@dataclass(frozen=True)
class ValidationGrid:
    """Every combination of ``D`` (px) and ``omega`` (rad/s) at fixed ``R`` (px) and ``phi``
    (rad). Raises GridError for an empty or non-finite grid."""

    name: str
    R: float
    phi: float
    D: tuple[float, ...]
    omega: tuple[float, ...]

    def __post_init__(self) -> None:
        for key in ("D", "omega"):
            values = tuple(float(v) for v in getattr(self, key))
            if not values:
                raise GridError(f"grid {self.name!r}: {key} is empty; a validation needs at least one value")
            if not all(math.isfinite(v) for v in values):
                raise GridError(f"grid {self.name!r}: {key} has non-finite values {values}")
            object.__setattr__(self, key, values)
        for key in ("R", "phi"):
            v = float(getattr(self, key))
            if not math.isfinite(v):
                raise GridError(f"grid {self.name!r}: {key} must be finite, got {v}")
            object.__setattr__(self, key, v)
        if self.R <= 0:
            raise GridError(f"grid {self.name!r}: R must be > 0 px, got {self.R}")
        if any(o == 0 for o in self.omega):
            raise GridError(f"grid {self.name!r}: omega must be non-zero, got {self.omega}")

    @classmethod
    def paper(cls) -> "ValidationGrid":
        """The paper's grid: R = 1200 px, φ = 0, 10 D in 1150–1305 px × 7 Ω in 223–655 rad/s."""
        return cls(
            "paper",
            1200.0,
            0.0,
            tuple(np.linspace(1150.0, 1305.0, 10)),
            tuple(np.linspace(223.0, 655.0, 7)),
        )

    @property
    def points(self) -> list[ValidationPoint]:
        """The runs, D-major."""
        return [ValidationPoint(self.R, d, self.phi, o) for d in self.D for o in self.omega]

    def __len__(self) -> int:
        return len(self.D) * len(self.omega)

    def describe(self) -> dict:
        """The grid as a plain dict."""
        return {"name": self.name, "R": self.R, "phi": self.phi, "D": list(self.D), "omega": list(self.omega)}


def _values(key: str, text: str) -> tuple[float, ...]:
    parts = text.split(":")
    try:
        nums = [float(p) for p in parts]
    except ValueError:
        raise GridError(f"grid {key}={text!r}: not a number or lo:hi:count") from None
    if len(nums) == 1:
        return (nums[0],)
    if len(nums) != 3 or not nums[2].is_integer():
        raise GridError(f"grid {key}={text!r}: a range is lo:hi:count with an integer count")
    lo, hi, n = nums[0], nums[1], int(nums[2])
    if n < 1:
        raise GridError(f"grid {key}={text!r}: the range is empty (count {n})")
    if lo > hi:
        raise GridError(f"grid {key}={text!r}: the range is empty (lo {lo:g} > hi {hi:g})")
    if n == 1 and lo != hi:
        raise GridError(f"grid {key}={text!r}: one value needs lo == hi")
    return tuple(np.linspace(lo, hi, n))


def parse_grid(spec: str) -> ValidationGrid:
    """``"paper"`` or a spec ``R=…,phi=…,D=lo:hi:n,omega=lo:hi:n`` (see the module docstring).

    R defaults to 1200 px and phi to 0. Raises GridError naming the key for an unknown key,
    a malformed value or an empty range.
    """
    text = spec.strip()
    if text == "paper":
        return ValidationGrid.paper()
    fields: dict[str, str] = {}
    for item in filter(None, (p.strip() for p in text.split(","))):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or key not in ("R", "phi", "D", "omega"):
            raise GridError(f"grid spec {spec!r}: unknown item {item!r}; use R=, phi=, D=, omega= or 'paper'")
        fields[key] = value.strip()
    for key in ("D", "omega"):
        if key not in fields:
            raise GridError(f"grid spec {spec!r}: {key} is missing (e.g. {key}=lo:hi:count)")
    R = _values("R", fields.get("R", "1200"))
    phi = _values("phi", fields.get("phi", "0"))
    if len(R) != 1 or len(phi) != 1:
        raise GridError(f"grid spec {spec!r}: R and phi take one value each")
    return ValidationGrid("custom", R[0], phi[0], _values("D", fields["D"]), _values("omega", fields["omega"]))
