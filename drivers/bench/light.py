"""The bench's light from the SLM's hologram to the detector's volts, on any clock.

One physics for every rig of simulated devices: the virtual bench (:mod:`~angvel.drivers.bench.virtual`,
all on its simulated clock) and a rig of simulated devices behind their real transports
(:mod:`~angvel.drivers.bench.coupled`, on the host's clock):

* :class:`BenchLight` — the hologram on the simulated SLM sets the beam's power on each DMD
  mirror (:func:`~angvel.drivers.bench.imperfections.mirror_power_map`, through the computed
  optics of :func:`~angvel.drivers.bench.imperfections.make_simulated_slm`); the mirror states the
  DLPC350 emulator shows at a VSYNC become lit stretches of time (:class:`MirrorLight`); the
  photodetector turns the power they send into volts
  (:class:`~angvel.drivers.daq.sim.photodetector.Photodetector`).
* :class:`MirrorLight` — the lit stretches: (start s, stop s, power W) per mirror state, the
  power being the beam's power summed over the mirrors that are on; the power at any time.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from angvel.drivers.bench.imperfections import (
    BenchImperfections,
    BenchOptics,
    make_simulated_slm,
    mirror_power_map,
)
from angvel.drivers.daq.sim.photodetector import Photodetector
from angvel.instrument.optics.dmd_geometry import BeamOnDmd

__all__ = ["BenchLight", "MirrorLight"]

#: Distinct mirror images whose summed power is remembered (a held frame is summed once).
POWER_CACHE_SIZE = 64


class MirrorLight:
    """Stretches of light from the DMD's mirrors (module docstring): :meth:`add` the mirror
    states shown at a VSYNC, ask :meth:`power` at increasing times. ``segments`` is the list of
    (start s, stop s, power W) still to be seen; stretches that end before a time asked for are
    dropped then (and, with :meth:`forget_before`, when nobody asks)."""

    def __init__(self) -> None:
        self.segments: list[tuple[float, float, float]] = []
        self._sums: dict[int, tuple[Any, float]] = {}  # id(image) -> (image, Σ power)
        self._map_id = -1

    def add(self, t: float, states: Sequence[Any], power_map: np.ndarray | None, *,
            until: float | None = None) -> None:
        """The mirror states a VSYNC at time ``t`` (s) brought (each with ``image``, ``entry``,
        ``period_us``, ``exposure_us``), lit for their exposure under ``power_map`` (W per
        mirror; None: no beam, no light). ``until``: the next VSYNC's time, where they stop at
        the latest (None: they run their exposure)."""
        if power_map is None:
            return
        if id(power_map) != self._map_id:
            self._sums.clear()
            self._map_id = id(power_map)
        for s in states:
            if not s.image.any():
                continue
            start = t + s.entry * s.period_us * 1e-6
            stop = start + s.exposure_us * 1e-6
            if until is not None:
                stop = min(stop, until)
            if stop > start:
                self.segments.append((start, stop, self._sum(power_map, s.image)))

    def _sum(self, power_map: np.ndarray, image: np.ndarray) -> float:
        cached = self._sums.get(id(image))
        if cached is not None and cached[0] is image:
            return cached[1]
        if len(self._sums) >= POWER_CACHE_SIZE:
            self._sums.clear()
        total = float(power_map[image].sum())
        self._sums[id(image)] = (image, total)
        return total

    def clip(self, at: float) -> None:
        """End every stretch at ``at`` (s) at the latest: the mirrors change then."""
        self.segments = [(a, min(b, at), p) for a, b, p in self.segments if a < at]

    def forget_before(self, t: float) -> None:
        """Drop the stretches that end before ``t`` (s)."""
        self.segments = [s for s in self.segments if s[1] > t]

    def power(self, t: np.ndarray) -> np.ndarray:
        """Power reaching the detector at times ``t`` (s, increasing), W (0 where no mirror is
        lit). Stretches over before ``t[-1]`` are dropped: later calls ask for later times."""
        segs = self.segments
        out = np.zeros(t.size)
        if segs:
            starts = np.array([s[0] for s in segs])
            stops = np.array([s[1] for s in segs])
            powers = np.array([s[2] for s in segs])
            i = np.searchsorted(starts, t, side="right") - 1
            ok = i >= 0
            ok[ok] &= t[ok] < stops[i[ok]]
            out[ok] = powers[i[ok]]
            # keep only what later samples can still see
            self.segments = [s for s in segs if s[1] > float(t[-1])]
        return out


class BenchLight:
    """The bench's optics and detector (module docstring): the simulated SLM
    (:attr:`slm`, made by :func:`~angvel.drivers.bench.imperfections.make_simulated_slm` from
    ``optics`` and ``imperfections``), the beam's power on each mirror for the hologram shown
    (:attr:`mirror_power_w`, W; None before one is), the mirrors' light (:attr:`mirrors`) and
    the photodetector (:attr:`detector`, its noise from ``rng``). ``placement``: where the beam
    axis lies on the DMD (default: the array centre). The SLM is open once made."""

    def __init__(self, imperfections: BenchImperfections, optics: BenchOptics, rng: np.random.Generator,
                 placement: BeamOnDmd | None = None) -> None:
        self.imperfections = imperfections
        self.optics = optics
        self.placement = placement if placement is not None else BeamOnDmd(px_um=optics.dmd_px_um)
        self.slm = make_simulated_slm(optics, imperfections)
        self.detector = Photodetector(imperfections.detector_noise, rng, gain_v_per_w=optics.gain_v_per_w,
                                      dark_v=optics.dark_v)
        self.mirrors = MirrorLight()
        self.mirror_power_w: np.ndarray | None = None
        self.slm.open()

    def beam_for(self, hologram: Any) -> np.ndarray:
        """Show ``hologram`` (a :class:`~angvel.instrument.optics.hologram.Hologram` or a gray
        frame) on the simulated SLM and return the beam's power on each mirror, W, without
        making it the beam in use (:meth:`use_beam`). Raises the SLM's HologramFormatError."""
        self.slm.show(hologram)
        return mirror_power_map(self.slm, self.placement, self.optics.laser_power_w)

    def use_beam(self, power_w: np.ndarray | None) -> None:
        """Make ``power_w`` (W per mirror, from :meth:`beam_for`; None: no beam) the beam on the
        mirrors from now on."""
        self.mirror_power_w = power_w

    def show(self, hologram: Any) -> None:
        """Show ``hologram`` and make its beam the one on the mirrors."""
        self.use_beam(self.beam_for(hologram))

    def vsync(self, t: float, states: Sequence[Any], *, until: float | None = None) -> None:
        """The mirror states the DMD shows from the VSYNC at ``t`` (s), lit by the beam in use
        (:meth:`MirrorLight.add`)."""
        self.mirrors.add(t, states, self.mirror_power_w, until=until)

    def optical_power(self, t: np.ndarray) -> np.ndarray:
        """Power reaching the detector at times ``t`` (s, increasing), W; none (0 W) while no
        hologram is shown (the iris passes only the hologram's first order)."""
        return self.mirrors.power(t)

    def detector_volts(self, t: np.ndarray, fs_hz: float) -> np.ndarray:
        """The detector output at times ``t`` (s, increasing) sampled at ``fs_hz``, V."""
        return self.detector.volts(self.optical_power(t), t, fs_hz)

    def describe(self) -> dict:
        """Optics and imperfections as plain data, for a report."""
        o = self.optics
        return {
            "optics": {k: getattr(o, k) for k in o.__dataclass_fields__} | {"magnification": o.magnification},
            "imperfections": self.imperfections.describe(),
        }

    def close(self) -> None:
        """Close the simulated SLM (idempotent)."""
        self.slm.close()
