"""Blurred fields for drawn particle sizes and beam imperfections, without a rebuild per transit.

Building a blurred field (g * I, Eq. 1) costs an FFT convolution (≈ 0.13 s on the paper grid);
a training set draws a particle radius and a beam for every transit, so the fields are built
once, at a few radii, and every transit is sampled from them:

- **Radius and waist.** A beam scaled by s (w0 → s·w0) blurred by a disc of radius r is the
  unscaled beam blurred by a disc of radius r/s, evaluated at x/s and multiplied by s²
  (substitute x' = s·u in the convolution integral). So both enter through one effective
  radius r/s; the bank holds fields at radii k·h (built on first use, h = 10 % of the scene's
  radius) and interpolates between the four nearest with cubic Lagrange weights (a field is
  smooth in r: the disc's rim sweeps a smooth intensity).
- **Petal imbalance and phase error.** With amplitude ratio a of the −l to the +l beam and a
  relative-phase error δ, I = ½·u(ρ)·[1 + V·cos(2lφ − α − δ)], V = 2a/(1 + a²) (total power
  kept; a = 1, δ = 0 is the scene's own petal beam). Blurring is linear, so the field is
  B₀ + V·(cos δ·B_c + sin δ·B_s) with three basis fields per radius.
- **Ellipticity** (axis ratio q, major axis at angle θ): an area-preserving stretch of the
  coordinates, applied to the blurred field — which stretches the particle's disc with the
  beam; the error of that is of order (q − 1)·(r/w0)², 0.3 % of the field for q = 1.06 on the
  paper scene.
- **Pedestal** (zero-order and stray light): b·exp(−2ρ²/ρ_b²) with ρ_b the beam's lit radius,
  added after blurring as b·exp(−2ρ²/ρ_b²)·πr² (a disc of radius r ≪ ρ_b collects πr² of a
  slowly varying background; relative error ≈ (r/ρ_b)²).

Everything is float64; the bank keeps only the radii that transits used (an LRU of at most
``max_nodes`` radii).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from scipy import ndimage, signal

from angvel.instrument.errors import ParameterError
from angvel.instrument.sim.beams import Beam, PetalBeam, _LGBase
from angvel.instrument.sim.grid import Grid
from angvel.instrument.sim.nuisance import Conditions
from angvel.instrument.sim.particle import disc_kernel

#: Node spacing of the bank as a fraction of the scene's particle radius.
NODE_FRACTION = 0.1


@dataclass(frozen=True)
class _Node:
    """Basis fields at one effective radius: B₀ (and B_c, B_s for a petal beam), px²."""

    radius: float
    b0: np.ndarray
    bc: np.ndarray | None
    bs: np.ndarray | None


def _lit_radius(beam: Beam) -> float:
    if isinstance(beam, _LGBase):
        return beam.petal_radius
    return 0.5 * beam.extent()


class FieldBank:
    """Blurred fields of ``beam`` on ``grid`` for any particle radius and beam imperfection.

    beam: the scene's beam; kernel: the particle's kernel mode ("area" or "binary");
    nominal_radius: the scene's particle radius, px (sets the node spacing);
    max_nodes: radii kept in memory (each node is 1–3 fields of the grid's size).
    Raises ParameterError for a non-positive radius.
    """

    def __init__(self, beam: Beam, kernel: str, grid: Grid, nominal_radius: float, max_nodes: int = 16) -> None:
        if not (math.isfinite(nominal_radius) and nominal_radius > 0):
            raise ParameterError(f"nominal_radius must be > 0 px, got {nominal_radius!r}")
        self.beam = beam
        self.kernel = kernel
        self.grid = grid
        self.h = NODE_FRACTION * float(nominal_radius)
        self.max_nodes = int(max_nodes)
        self.builds = 0
        self._nodes: OrderedDict[int, _Node] = OrderedDict()
        self._petal = isinstance(beam, PetalBeam)
        x, y = grid.pixel_centres()
        self._x = x[np.newaxis, :]
        self._y = y[:, np.newaxis]
        self._lit = _lit_radius(beam)

    # -- nodes ---------------------------------------------------------------------------------
    def _bases(self) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        if self._petal:
            b = self.beam
            assert isinstance(b, PetalBeam)
            rho2 = self._x * self._x + self._y * self._y
            half_u = 0.5 * b._radial(rho2)
            arg = 2 * abs(b.l) * np.arctan2(self._y, self._x) - b.phase
            return half_u, half_u * np.cos(arg), half_u * np.sin(arg)
        return self.beam.intensity(self._x, self._y), None, None

    def _node(self, k: int) -> _Node:
        found = self._nodes.get(k)
        if found is not None:
            self._nodes.move_to_end(k)
            return found
        r = k * self.h
        kern = disc_kernel(r, self.kernel)
        b0, bc, bs = self._bases()

        def blur(base: np.ndarray | None) -> np.ndarray | None:
            if base is None:
                return None
            out = signal.fftconvolve(base, kern, mode="same")
            out.setflags(write=False)
            return out

        b0_blurred = blur(b0)
        assert b0_blurred is not None
        node = _Node(r, b0_blurred, blur(bc), blur(bs))
        self.builds += 1
        self._nodes[k] = node
        if len(self._nodes) > self.max_nodes:
            self._nodes.popitem(last=False)
        return node

    def _stencil(self, r_eff: float) -> list[tuple[int, float]]:
        """Nodes and cubic Lagrange weights for the effective radius ``r_eff`` (px)."""
        t = r_eff / self.h
        k0 = max(1, int(math.floor(t)) - 1)  # radius-0 node does not exist: stencil moves up
        ks = [k0 + i for i in range(4)]
        out = []
        for i, k in enumerate(ks):
            w = 1.0
            for j, m in enumerate(ks):
                if j != i:
                    w *= (t - m) / (k - m)
            out.append((k, w))
        return out

    # -- sampling ------------------------------------------------------------------------------
    def sample(self, x: np.ndarray, y: np.ndarray, c: Conditions) -> np.ndarray:
        """Collected power (px² × relative intensity) of a particle at beam-frame points
        ``(x, y)`` (px) under the conditions ``c`` (radius, waist, imbalance, phase error,
        ellipticity, pedestal, pixel snapping).

        Raises ParameterError for a non-positive radius or waist, an imbalance or phase error
        on a beam without petals, or an ellipticity < 1.
        """
        r, s = c.particle_radius, c.waist
        if not (r > 0 and s > 0):
            raise ParameterError(f"particle radius and waist factor must be > 0, got {r!r} and {s!r}")
        if c.ellipticity < 1:
            raise ParameterError(f"ellipticity (axis ratio) must be >= 1, got {c.ellipticity!r}")
        if not self._petal and (c.imbalance != 1.0 or c.phase_error != 0.0):
            raise ParameterError("petal imbalance and phase error need a petal beam")
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        g = self.grid
        if c.pixel_snap:
            row, col = g.to_index(x, y)
            x, y = g.to_beam_frame(np.rint(row), np.rint(col))
        u, v = x / s, y / s
        if c.ellipticity != 1.0:
            # stretch by 1/√q along the major axis and √q across it (area kept)
            cth, sth = math.cos(c.ellipticity_angle), math.sin(c.ellipticity_angle)
            a = cth * u + sth * v
            b = -sth * u + cth * v
            rq = math.sqrt(c.ellipticity)
            a, b = a / rq, b * rq
            u, v = cth * a - sth * b, sth * a + cth * b
        row, col = g.to_index(u, v)
        coords = (row, col)
        vis = 2 * c.imbalance / (1 + c.imbalance * c.imbalance)
        wc, ws = vis * math.cos(c.phase_error), vis * math.sin(c.phase_error)
        out = np.zeros(x.shape, dtype=np.float64)
        for k, w in self._stencil(r / s):
            node = self._node(k)
            f = node.b0
            if self._petal:
                assert node.bc is not None and node.bs is not None
                f = node.b0 + wc * node.bc + ws * node.bs
            out += w * ndimage.map_coordinates(f, coords, order=1, prefilter=False, mode="nearest")
        out *= s * s
        if c.pedestal:
            rho2 = x * x + y * y
            out += c.pedestal * math.pi * r * r * np.exp(-2 * rho2 / (self._lit * self._lit))
        # FFT round-off leaves ~1e-16 × peak below zero where the field is dark (see blur_by_disc)
        np.maximum(out, 0.0, out=out)
        return out
