"""The virtual bench: simulated SLM → simulated DMD → photodetector → simulated DAQ, on one clock.

Physics (paper Sec. 3.1, Fig. 3a). The SLM's hologram sets the beam at the DMD through the
computed optics of :class:`~angvel.drivers.slm.simulated.SimulatedSLM` (input beam → panel → 4f
relay with iris); the DMD — the DLPC350 emulator, configured by the real
:class:`~angvel.drivers.dmd.lightcrafter.LightCrafter4500` driver over its pyusb backend — shows, one
VSYNC after each video-port frame, the binary mirror images of its LUT; the photodetector sees

    P(t) = Σ_{mirrors on at t} I(mirror) · A_mirror          (W)
    V(t) = G·P(t)·(1 + d(t) + n_RIN(t)) + V_dark + v(t) + n(t)  (V)

with I the beam's intensity at the mirror centre (W/px², from the SLM model), A_mirror the
mirror area (7.6² µm²), G = responsivity × load (V/W), d a 1/f-ish drift of the laser power,
n_RIN white relative intensity noise, v a 1/f-ish drift of the dark level and n white detector
noise; the DAQ samples V at fs with a 16-bit ADC over its range.

Time. :class:`BenchClock` is the one clock of the bench: the DMD driver's waits, the
emulator's timers, the video port's VSYNCs (60 Hz) and the DAQ's samples all run on it.
``clock="free"`` advances simulated time as fast as it computes (validation runs); ``"paced"``
keeps it in step with the wall clock (real time).

Default imperfections (:meth:`BenchImperfections.default`): the input beam is not quite
Gaussian — ellipticity 1.15 plus a round halo holding 12.8 % of the power at 3 w_in, which
makes the paper's Gaussian-fit area deviation 7.0 % (Sec. 3.2); the hologram is quantised to the
SDE1024's 8-bit levels; the detector has white RIN of 3.34e-3/√Hz (SNR 42 after the paper's
50 Hz smoothing, Sec. 3.1), 2 µV/√Hz white noise, 0.5 % rms power drift and 0.2 mV rms dark-level
drift (both 1/f-ish from 1.6 mHz to 16 Hz). :meth:`BenchImperfections.none` removes all of
them (a Gaussian beam, a 16-bit panel, a noiseless detector).

The bench is one of the rigs :func:`angvel.drivers.compose.build_rig` composes from a rig file
(:class:`angvel.instrument.acquire.rig.RigConfig`); :class:`HardwareRig` is the other.

Modules: :mod:`~angvel.drivers.bench.base` (what a validation rig is: :class:`ValidationRig`,
:class:`AcquisitionSettings`, :class:`Recording`), :mod:`~angvel.drivers.bench.imperfections`
(imperfections, optics, the beam on the mirrors), :mod:`~angvel.drivers.bench.clock`,
:mod:`~angvel.drivers.bench.video_port`, :mod:`~angvel.drivers.bench.virtual`,
:mod:`~angvel.drivers.bench.hardware`, :mod:`~angvel.drivers.bench.timing` (frame times). The
photodetector and the bench DAQ that samples it are simulated DAQ parts
(:mod:`angvel.drivers.daq.sim.photodetector`, :mod:`angvel.drivers.daq.sim.bench`), so that the
DAQ registry lists the bench DAQ without importing the bench; :class:`BenchDaq` is named here too.
"""

from __future__ import annotations

from angvel.drivers.bench.base import AcquisitionSettings, Recording, ValidationRig
from angvel.drivers.bench.clock import BenchClock
from angvel.drivers.bench.errors import BenchError
from angvel.drivers.bench.hardware import HardwareRig
from angvel.drivers.bench.imperfections import (
    BenchImperfections,
    BenchOptics,
    make_simulated_slm,
    mirror_power_map,
    panel_model,
)
from angvel.drivers.bench.timing import DMD_LATENCY_VSYNCS, MIRROR_PITCH_UM, VSYNC_HZ
from angvel.drivers.bench.video_port import SimulatedVideoPort
from angvel.drivers.bench.virtual import VirtualBench
from angvel.drivers.daq.sim.bench import BenchDaq

__all__ = [
    "DMD_LATENCY_VSYNCS",
    "MIRROR_PITCH_UM",
    "VSYNC_HZ",
    "AcquisitionSettings",
    "BenchClock",
    "BenchDaq",
    "BenchError",
    "BenchImperfections",
    "BenchOptics",
    "HardwareRig",
    "Recording",
    "SimulatedVideoPort",
    "ValidationRig",
    "VirtualBench",
    "make_simulated_slm",
    "mirror_power_map",
    "panel_model",
]
