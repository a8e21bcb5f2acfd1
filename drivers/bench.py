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

:func:`build_rig` makes a rig (this bench, or real devices) from an
:class:`angvel.instrument.validate.rig.RigConfig`.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, replace
from typing import Any, Callable

import numpy as np
from scipy import ndimage, signal

from angvel.instrument.checks import nonnegative_float, positive_float
from angvel.instrument.errors import AngvelError, ParameterError
from angvel.instrument.sim.grid import Grid
from angvel.instrument.validate.rig import AcquisitionSettings, RigConfig, RigConfigError, Recording

from angvel.drivers.daq.base import DaqConfig, DaqConstraints, DaqDriver, DaqIdentity, RawBlock
from angvel.drivers.dmd.emulator import MirrorState
from angvel.drivers.dmd.emulator_usb import SimulatedDlpc350Backend
from angvel.instrument.optics.dmd_geometry import BeamOnDmd
from angvel.drivers.dmd.lightcrafter import LightCrafter4500
from angvel.drivers.dmd.video import DmdVideo, PlaybackMode
from angvel.instrument.optics.carrier import BlazedCarrier
from angvel.instrument.optics.fields import InputBeam
from angvel.instrument.optics.hologram import Hologram
from angvel.instrument.optics.slm_models import SLMModel, slm_model
from angvel.instrument.optics.relay import Iris, Telescope4f
from angvel.drivers.slm.simulated import SimulatedSLM

#: Video-port frame rate of the LightCrafter 4500, Hz.
VSYNC_HZ = 60.0
#: VSYNCs between a video frame reaching the DLPC350 and its patterns on the mirrors (UG Fig. 4-4).
DMD_LATENCY_VSYNCS = 1
#: Mirror side of the DLP4500, µm.
MIRROR_PITCH_UM = 7.6


class BenchError(AngvelError):
    """The bench is used in a state that does not allow it (no hologram shown, DMD not playing)."""


# --- imperfections ------------------------------------------------------------------------------


@dataclass(frozen=True)
class BenchImperfections:
    """What makes the virtual bench differ from the ideal (module docstring).

    input_ellipticity: ε = w_y/w_x of the laser beam on the SLM; input_halo_fraction: power
    fraction in a round halo of waist ``input_halo_waist_ratio``·w_in; slm_bit_depth: gray
    levels of the panel (8 = SDE1024; 16 ≈ continuous phase); rin_per_rthz: white relative
    intensity noise, 1/√Hz (one-sided); noise_v_per_rthz: white detector noise, V/√Hz;
    power_drift_rms: 1/f-ish relative laser-power drift, rms; offset_drift_rms_v: 1/f-ish
    drift of the dark level, V rms. Raises ParameterError for negative values.
    """

    input_ellipticity: float = 1.15
    input_halo_fraction: float = 0.128
    input_halo_waist_ratio: float = 3.0
    slm_bit_depth: int = 8
    rin_per_rthz: float = 3.34e-3
    noise_v_per_rthz: float = 2e-6
    power_drift_rms: float = 5e-3
    offset_drift_rms_v: float = 2e-4

    def __post_init__(self) -> None:
        positive_float("input_ellipticity", self.input_ellipticity)
        nonnegative_float("input_halo_fraction", self.input_halo_fraction)
        positive_float("input_halo_waist_ratio", self.input_halo_waist_ratio)
        for name in ("rin_per_rthz", "noise_v_per_rthz", "power_drift_rms", "offset_drift_rms_v"):
            nonnegative_float(name, getattr(self, name))
        if self.slm_bit_depth not in range(1, 17):
            raise ParameterError(f"slm_bit_depth must be 1..16, got {self.slm_bit_depth!r}")

    @classmethod
    def default(cls) -> "BenchImperfections":
        """The documented defaults (module docstring)."""
        return cls()

    @classmethod
    def none(cls) -> "BenchImperfections":
        """An ideal bench: Gaussian beam, 16-bit phase levels, noiseless detector."""
        return cls(1.0, 0.0, 3.0, 16, 0.0, 0.0, 0.0, 0.0)

    @classmethod
    def named(cls, name: str) -> "BenchImperfections":
        """``"default"`` or ``"none"``. Raises ParameterError otherwise."""
        if name == "default":
            return cls.default()
        if name == "none":
            return cls.none()
        raise ParameterError(f"imperfections must be 'default' or 'none', got {name!r}")

    def input_beam(self, waist_um: float) -> InputBeam:
        """The laser beam on the SLM for a nominal waist ``waist_um`` (µm)."""
        return InputBeam(waist_um, self.input_ellipticity, self.input_halo_fraction, self.input_halo_waist_ratio)

    def describe(self) -> dict:
        """The imperfections as a plain dict."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class BenchOptics:
    """The optical layout of the bench (paper Fig. 3a) and its photodetector.

    slm_model: panel name; w0_slm_um: target petal waist at the SLM, µm (what the hologram
    is designed for); input_waist_um: nominal laser waist on the SLM, µm (default 2.5·w0);
    carrier_period_px / carrier_angle_deg: the blazed grating; focal_length_1_mm: f1;
    w0_dmd_px: the petal waist the 4f relay must make at the DMD, px (sets M = w0_DMD·p/w0_SLM);
    dmd_px_um: the DMD grid's px, µm; laser_power_w: HeNe power on the SLM, W (HNL050LB: 5 mW);
    responsivity_a_per_w: photodiode responsivity, A/W; load_ohm: transimpedance, Ω;
    dark_v: detector output with no light, V.
    """

    slm_model: str = "SDE1024"
    w0_slm_um: float = 1000.0
    input_waist_um: float = 2500.0
    carrier_period_px: float = 8.0
    carrier_angle_deg: float = 0.0
    focal_length_1_mm: float = 200.0
    w0_dmd_px: float = 93.84
    dmd_px_um: float = 7.637
    laser_power_w: float = 5e-3
    responsivity_a_per_w: float = 0.42
    load_ohm: float = 2e5
    dark_v: float = 5e-3

    @property
    def magnification(self) -> float:
        """M = f2/f1 of the 4f relay."""
        return self.w0_dmd_px * self.dmd_px_um / self.w0_slm_um

    @property
    def gain_v_per_w(self) -> float:
        """G = responsivity × load, V/W."""
        return self.responsivity_a_per_w * self.load_ohm

    @property
    def carrier(self) -> BlazedCarrier:
        """The blazed carrier the hologram and the iris use."""
        return BlazedCarrier(self.carrier_period_px, math.radians(self.carrier_angle_deg))


def make_simulated_slm(optics: BenchOptics, imperfections: BenchImperfections) -> SimulatedSLM:
    """The bench's SLM: the panel with ``imperfections.slm_bit_depth`` levels, the imperfect
    input beam, the 4f relay and an iris on the +1 order."""
    model = panel_model(optics, imperfections)
    telescope = Telescope4f(optics.focal_length_1_mm, optics.magnification)
    iris = Iris.on_order(optics.carrier, model.pitch_um, telescope)
    beam = imperfections.input_beam(optics.input_waist_um)
    return SimulatedSLM(model, beam, telescope, iris, response=model.default_lut(), serial="SIM-BENCH")


def panel_model(optics: BenchOptics, imperfections: BenchImperfections) -> SLMModel:
    """The SLM panel as the bench models it (the named model at the imperfections' bit depth)."""
    model = slm_model(optics.slm_model)
    if imperfections.slm_bit_depth != model.bit_depth:
        model = replace(model, bit_depth=imperfections.slm_bit_depth)
    return model


# --- the beam on the mirrors -------------------------------------------------------------------


def mirror_power_map(slm: SimulatedSLM, placement: BeamOnDmd, laser_power_w: float) -> np.ndarray:
    """Optical power on each mirror, W, (rows, cols) of the mirror array.

    The SLM model gives |u|² = power per DMD px (of ``placement.px_um``) for unit power on the
    panel, on a px grid covering the array; a cubic spline carries it to the diamond lattice's
    mirror centres; × mirror area / px area × laser power. Σ over all mirrors = first-order
    efficiency × laser power (the whole beam lands on the array).
    """
    a = placement.array
    (u0, u1), (v0, v1) = a.u_span_um, a.v_span_um
    width = int(math.ceil((u1 - u0) / placement.px_um)) + 9
    height = int(math.ceil((v1 - v0) / placement.px_um)) + 9
    grid = Grid(width, height, pixel_pitch_um=placement.px_um)
    # the grid is centred on the beam axis: make it cover the array around that axis
    cx = 0.5 * (u0 + u1) - placement.axis_u_um
    cy = placement.axis_v_um - 0.5 * (v0 + v1)
    if abs(cx) > 1e-9 or abs(cy) > 1e-9:
        extra = 2 * int(math.ceil(max(abs(cx), abs(cy)) / placement.px_um)) + 2
        grid = Grid(width + extra, height + extra, pixel_pitch_um=placement.px_um)
    u = slm.dmd_field(grid)
    per_px = (u * u.conj()).real
    rows = np.arange(a.rows)[:, None]
    cols = np.arange(a.columns)[None, :]
    x, y = np.broadcast_arrays(*placement.mirror_beam_px(rows, cols))
    r, c = grid.to_index(x, y)
    coeff = ndimage.spline_filter(per_px, order=3)
    on_mirror = ndimage.map_coordinates(coeff, (r, c), order=3, prefilter=False, mode="constant", cval=0.0)
    area_ratio = (a.mirror_pitch_um / placement.px_um) ** 2
    return np.clip(on_mirror, 0.0, None) * area_ratio * laser_power_w


# --- one clock ----------------------------------------------------------------------------------


class BenchClock:
    """Simulated time shared by every device of the bench, with a 60 Hz VSYNC tick.

    paced: simulated time is wall-clock time since the clock was made (real time), instead of
    running free. ``sleep``/``advance`` move time forward and call the tick handler at every
    VSYNC crossed (k-th VSYNC at k/tick_hz s), with ``now()`` equal to that VSYNC's time while
    it runs; a paced clock first catches up with the wall clock (ticks that fell due while
    the host computed are handled then, each at its own time). Implements the
    :class:`angvel.drivers.dmd.clock.Clock` protocol. Thread-safe.
    """

    def __init__(self, paced: bool = False, tick_hz: float = VSYNC_HZ) -> None:
        self.paced = bool(paced)
        self.tick_hz = positive_float("tick_hz", tick_hz)
        self._t = 0.0
        self._next_tick = 0
        self._handler: Callable[[int, float], None] | None = None
        self._lock = threading.RLock()
        self._in_tick = False
        self._wall0 = time.monotonic()

    def set_tick_handler(self, handler: Callable[[int, float], None] | None) -> None:
        """Call ``handler(k, t)`` at each VSYNC from now on."""
        with self._lock:
            self._handler = handler

    def now(self) -> float:
        """Simulated time, s."""
        with self._lock:
            if self.paced and not self._in_tick:
                self._run_to(time.monotonic() - self._wall0, pace=False)
            return self._t

    def tick_time(self, k: int) -> float:
        """Time of VSYNC ``k``, s."""
        return k / self.tick_hz

    @property
    def next_tick(self) -> int:
        """Index of the next VSYNC to come."""
        return self._next_tick

    def sleep(self, seconds: float) -> None:
        """Advance simulated time by ``seconds`` (negative: 0), ticking on the way; a paced
        clock waits that long in real time."""
        with self._lock:
            start = self.now()
            self._run_to(start + max(0.0, float(seconds)), pace=self.paced)

    advance = sleep

    def _run_to(self, target: float, pace: bool) -> None:
        while self.tick_time(self._next_tick) <= target:
            k = self._next_tick
            self._next_tick += 1
            self._t = max(self._t, self.tick_time(k))
            if pace:
                self._pace()
            if self._handler is not None:
                self._in_tick = True
                try:
                    self._handler(k, self._t)
                finally:
                    self._in_tick = False
        self._t = max(self._t, target)
        if pace:
            self._pace()

    def _pace(self) -> None:
        time.sleep(max(0.0, self._wall0 + self._t - time.monotonic()))


# --- the photodetector's noise ----------------------------------------------------------------


class OneOverFDrift:
    """A 1/f-ish random drift: the sum of AR(1) processes with time constants ``taus_s``
    (equal variance each), sampled at ``rate_hz`` and interpolated linearly; rms ``rms``.
    Values must be asked for at non-decreasing times (a stream)."""

    def __init__(
        self,
        rms: float,
        rng: np.random.Generator,
        taus_s: tuple[float, ...] = (0.01, 0.1, 1.0, 10.0, 100.0),
        rate_hz: float = 1000.0,
    ) -> None:
        self.rms = nonnegative_float("drift rms", rms)
        self._rng = rng
        self._rate = positive_float("drift rate_hz", rate_hz)
        self._a = np.exp(-1.0 / (self._rate * np.asarray(taus_s, dtype=np.float64)))
        self._sigma = self.rms / math.sqrt(len(taus_s))
        self._state = self._sigma * rng.standard_normal(len(taus_s))
        self._k0 = 0
        self._values = np.array([self._state.sum()])

    def values(self, t: np.ndarray) -> np.ndarray:
        """The drift at times ``t`` (s, non-decreasing, not before the last call's start)."""
        if self.rms == 0.0 or t.size == 0:
            return np.zeros(t.size)
        need = int(math.ceil(float(t[-1]) * self._rate)) + 1
        have = self._k0 + self._values.size
        if need >= have:
            m = need - have + 1
            w = self._rng.standard_normal((m, self._a.size))
            new = np.empty((m, self._a.size))
            for j, a in enumerate(self._a):
                b = [math.sqrt(1.0 - a * a) * self._sigma]
                new[:, j], zf = signal.lfilter(b, [1.0, -a], w[:, j], zi=[a * self._state[j]])
                self._state[j] = new[-1, j]
            self._values = np.concatenate([self._values, new.sum(axis=1)])
        keep = max(0, int(math.floor(float(t[0]) * self._rate)) - self._k0)
        self._values = self._values[keep:]
        self._k0 += keep
        return np.interp(t * self._rate, self._k0 + np.arange(self._values.size), self._values)


class Photodetector:
    """The photodiode and its amplifier: V = G·P·(1 + d + n_RIN) + V_dark + v + n (module
    docstring). rng: seeded generator (split into four streams)."""

    def __init__(self, optics: BenchOptics, imperfections: BenchImperfections, rng: np.random.Generator) -> None:
        self.gain = optics.gain_v_per_w
        self.dark_v = optics.dark_v
        self.imp = imperfections
        r_rin, r_noise, r_pd, r_od = rng.spawn(4)
        self._rng_rin, self._rng_noise = r_rin, r_noise
        self._power_drift = OneOverFDrift(imperfections.power_drift_rms, r_pd)
        self._offset_drift = OneOverFDrift(imperfections.offset_drift_rms_v, r_od)

    def volts(self, power_w: np.ndarray, t: np.ndarray, fs_hz: float) -> np.ndarray:
        """Detector output, V, for optical power ``power_w`` (W) at times ``t`` (s) sampled at fs."""
        imp = self.imp
        bandwidth = math.sqrt(0.5 * fs_hz)  # white noise of one-sided density S has std S·√(fs/2)
        rel = 1.0 + self._power_drift.values(t)
        if imp.rin_per_rthz > 0:
            rel = rel + imp.rin_per_rthz * bandwidth * self._rng_rin.standard_normal(t.size)
        v = self.gain * power_w * rel + self.dark_v + self._offset_drift.values(t)
        if imp.noise_v_per_rthz > 0:
            v = v + imp.noise_v_per_rthz * bandwidth * self._rng_noise.standard_normal(t.size)
        return v


# --- the video port -----------------------------------------------------------------------------


@dataclass
class _Playing:
    video: DmdVideo
    first_tick: int
    ends: np.ndarray  # cumulative VSYNC counts per video frame
    flips: list[float]
    cached: tuple[int, np.ndarray] | None = None


class SimulatedVideoPort:
    """The HDMI link into the DLPC350 emulator: at every VSYNC the frame of the video being
    played (or a dark frame) goes to ``device.feed_video_frame``, and the mirror states that
    come back become light segments (start s, stop s, optical power W) for the detector;
    ``power_map()`` gives the power on each mirror (W) at that moment."""

    def __init__(self, device: Any, clock: BenchClock, power_map: Callable[[], np.ndarray | None]) -> None:
        self.device = device
        self.clock = clock
        self._power_map = power_map
        self._dark = np.zeros((1140, 912, 3), dtype=np.uint8)
        self._playing: _Playing | None = None
        self.segments: list[tuple[float, float, float]] = []
        clock.set_tick_handler(self._on_vsync)

    def play(self, video: DmdVideo, first_tick: int) -> _Playing:
        """Show ``video`` from VSYNC ``first_tick`` on (its display schedule), then dark."""
        holds = np.array([h for _, h in video.display_schedule()], dtype=np.int64)
        self._playing = _Playing(video, first_tick, np.cumsum(holds), [])
        return self._playing

    def _frame_for(self, k: int) -> np.ndarray:
        p = self._playing
        if p is None or k < p.first_tick:
            return self._dark
        n = k - p.first_tick
        i = int(np.searchsorted(p.ends, n, side="right"))
        if i >= p.ends.size:
            self._playing = None
            return self._dark
        if p.cached is None or p.cached[0] != i:
            p.cached = (i, p.video.video_frame(i))
            p.flips.append(self.clock.tick_time(k))
        return p.cached[1]

    def _on_vsync(self, k: int, t: float) -> None:
        states: list[MirrorState] = self.device.feed_video_frame(self._frame_for(k))
        power = self._power_map()
        for s in states:
            if power is not None and s.image.any():
                start = t + s.entry * s.period_us * 1e-6
                self.segments.append((start, start + s.exposure_us * 1e-6, float(power[s.image].sum())))


# --- the DAQ ------------------------------------------------------------------------------------


class BenchDaq(DaqDriver):
    """The bench's DAQ (registry-style name ``"bench"``): samples the photodetector at fs on the
    bench clock. Constraints like the NI USB-6215 (≤ 250 kS/s, ±10/5/1/0.2 V), one channel,
    16-bit ADC. ``block_samples`` per read."""

    name = "bench"

    def __init__(self, bench: "VirtualBench", block_samples: int = 8192) -> None:
        super().__init__()
        self._bench = bench
        self._block = int(block_samples)
        self._cfg: DaqConfig | None = None
        self._t0 = 0.0
        self._count = 0

    def _do_open(self) -> tuple[DaqIdentity, DaqConstraints]:
        ident = DaqIdentity("angvel", "BENCH-DAQ", "BENCH0001", "1.0", "virtual bench")
        return ident, DaqConstraints(100.0, 250_000.0, (10.0, 5.0, 1.0, 0.2), (0,))

    def _do_close(self) -> None:
        self._cfg = None

    def _do_configure(self, config: DaqConfig) -> DaqConfig:
        self._cfg = config
        return config

    def _do_start(self) -> None:
        self._t0 = self._bench.clock.now()
        self._count = 0

    @property
    def start_time(self) -> float:
        """Bench time of sample 0 of the run, s."""
        return self._t0

    def _do_read(self, timeout_s: float) -> RawBlock | None:
        assert self._cfg is not None
        fs = self._cfg.rate_hz
        n = self._block
        if self._bench.clock.paced:
            n = max(1, min(n, int(timeout_s * fs)))
        t = self._t0 + (self._count + np.arange(n, dtype=np.float64)) / fs
        clock = self._bench.clock
        clock.sleep(max(0.0, float(t[-1]) - clock.now()))
        volts = self._bench.detector_volts(t, fs)
        lsb = float(np.float32(self._cfg.range_v / 32768.0))
        codes = np.clip(np.rint(volts / lsb), -32768, 32767)
        block = RawBlock(self._count, codes * lsb, self._bench.epoch + float(t[-1]))
        self._count += n
        return block

    def _do_stop(self) -> int | None:
        return self._count

    def _describe_port(self) -> str:
        return "virtual bench"


# --- the bench ----------------------------------------------------------------------------------


class VirtualBench:
    """The simulated rig of paper Fig. 3a on one clock (module docstring).

    imperfections: :class:`BenchImperfections`; optics: :class:`BenchOptics`; rng: seeded
    generator for the detector noise; paced: real-time instead of free-running;
    placement: where the beam axis lies on the DMD (default: the array centre).
    Use as a context manager or call :meth:`close`.
    """

    name = "virtual bench"

    def __init__(
        self,
        imperfections: BenchImperfections | None = None,
        optics: BenchOptics | None = None,
        rng: np.random.Generator | None = None,
        *,
        paced: bool = False,
        placement: BeamOnDmd | None = None,
        real_slm: Any = None,
    ) -> None:
        if rng is None:
            raise ParameterError("the virtual bench needs a seeded numpy.random.Generator (rng)")
        self.imperfections = imperfections if imperfections is not None else BenchImperfections.default()
        self.optics = optics if optics is not None else BenchOptics()
        self.placement = placement if placement is not None else BeamOnDmd(px_um=self.optics.dmd_px_um)
        self.clock = BenchClock(paced=paced)
        self.epoch = time.time()
        self.slm = make_simulated_slm(self.optics, self.imperfections)
        self.real_slm = real_slm
        self.backend = SimulatedDlpc350Backend(clock=self.clock)
        self.dmd = LightCrafter4500(backend=self.backend, clock=self.clock)
        self.port = SimulatedVideoPort(self.backend.device, self.clock, lambda: self.mirror_power_w)
        self.detector = Photodetector(self.optics, self.imperfections, rng)
        self.daq = BenchDaq(self)
        self.mirror_power_w: np.ndarray | None = None
        self.slm.open()
        if real_slm is not None:
            real_slm.open()
        self.dmd.open()
        self.daq.open()

    # -- devices --------------------------------------------------------------------------------

    @property
    def panel(self) -> SLMModel:
        """The SLM panel the bench models (design holograms for it)."""
        return self.slm.constraints

    def show_hologram(self, hologram: Hologram | np.ndarray) -> None:
        """Show a hologram on the SLM (and on the real screen, if one is attached); recompute
        the beam on the mirrors."""
        if self.real_slm is not None:
            self.real_slm.show(hologram)
        self.slm.show(hologram)
        self.mirror_power_w = mirror_power_map(self.slm, self.placement, self.optics.laser_power_w)

    def upload(self, video: DmdVideo) -> Any:
        """Configure, validate and start ``video`` on the DMD (the real driver, emulated device)."""
        return self.dmd.upload(video)

    def optical_power(self, t: np.ndarray) -> np.ndarray:
        """Power reaching the detector at times ``t`` (s, increasing), W."""
        if self.mirror_power_w is None:
            raise BenchError("no hologram is shown on the SLM: the bench has no beam")
        segs = self.port.segments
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
            self.port.segments = [s for s in segs if s[1] > float(t[-1])]
        return out

    def detector_volts(self, t: np.ndarray, fs_hz: float) -> np.ndarray:
        """The detector output at times ``t`` (s), V."""
        return self.detector.volts(self.optical_power(t), t, fs_hz)

    # -- a validation run ---------------------------------------------------------------------------

    def record(self, video: DmdVideo, acquisition: AcquisitionSettings) -> Recording:
        """Record the detector while ``video`` (already uploaded and running) plays: dark for
        ``acquisition.dark_s``, the video from the next VSYNC, dark again."""
        if self.mirror_power_w is None:
            raise BenchError("show a hologram before recording: the bench has no beam")
        daq, clock = self.daq, self.clock
        daq.configure(acquisition.rate_hz, acquisition.range_v, acquisition.channel)
        daq.start()
        t0 = daq.start_time
        fs = daq.config.rate_hz
        first_tick = int(math.ceil((t0 + acquisition.dark_s) * clock.tick_hz))
        self.port.play(video, first_tick)
        vsync = 1.0 / clock.tick_hz
        pb = video.playback
        holds = np.array([h for _, h in video.display_schedule()], dtype=np.int64)
        on_mirrors = first_tick + DMD_LATENCY_VSYNCS + np.concatenate([[0], np.cumsum(holds)[:-1]])
        per = pb.binary_per_video_frame
        k = np.arange(video.n_binary_frames)
        if pb.mode is PlaybackMode.VSYNC_24:
            duration = video.sequence.timing.period_us * 1e-6
            starts = on_mirrors[k // per] * vsync + (k % per) * duration
        else:
            duration = pb.vsyncs_per_video_frame * vsync
            starts = on_mirrors[k] * vsync
        video_end = (on_mirrors[-1] + holds[-1]) * vsync
        t_end = video_end + acquisition.dark_s
        chunks = []
        n_total = int(math.ceil((t_end - t0) * fs))
        got = 0
        while got < n_total:
            block = daq.read(timeout_s=1.0)
            if block is None:
                continue
            chunks.append(block.samples)
            got += block.samples.size
        daq.stop()
        samples = np.concatenate(chunks)[:n_total]
        return Recording(
            samples=samples,
            fs_hz=fs,
            frame_start_s=starts - t0,
            frame_duration_s=duration,
            dark_before_s=(0.0, first_tick * vsync - t0),
            dark_after_s=(video_end - t0, t_end - t0),
            lost_samples=daq.stats.lost_samples,
        )

    def describe(self) -> dict:
        """Devices, optics and imperfections, for the report."""
        o = self.optics
        return {
            "rig": self.name,
            "clock": "paced" if self.clock.paced else "free-running (simulated time)",
            "slm": f"simulated {self.panel.name} ({self.panel.bit_depth}-bit)"
            + ("" if self.real_slm is None else " + real screen"),
            "dmd": "LightCrafter4500 driver on the simulated DLPC350 (pyusb backend)",
            "daq": "bench DAQ (16-bit, simulated photodetector)",
            "optics": {k: getattr(o, k) for k in o.__dataclass_fields__} | {"magnification": o.magnification},
            "imperfections": self.imperfections.describe(),
        }

    def close(self) -> None:
        """Close every device (idempotent)."""
        self.daq.close()
        self.dmd.close()
        self.slm.close()
        if self.real_slm is not None:
            self.real_slm.close()
        self.clock.set_tick_handler(None)

    def __enter__(self) -> "VirtualBench":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- rigs from a configuration ------------------------------------------------------------------


class HardwareRig:
    """Real devices: an SLM on a screen (or external), the LightCrafter 4500 over USB with its
    video port on a screen, and a DAQ driver from :mod:`angvel.drivers.daq`. The DAQ is read on a
    thread while the video plays on the GUI thread; frame times come from the flip times
    plus one VSYNC of DMD latency, aligned to the DAQ's sample 0 by the host clocks (good to a
    block's latency, which the middle-of-frame averaging absorbs at slow frame rates).
    Untested on hardware."""

    name = "hardware rig"

    def __init__(self, slm: Any, dmd: Any, port: Any, daq: DaqDriver) -> None:
        self.slm, self.dmd, self.port, self.daq = slm, dmd, port, daq
        if slm is not None:
            slm.open()
        dmd.open()
        port.open()
        daq.open()

    @property
    def panel(self) -> SLMModel:
        """The SLM panel holograms are designed for (the SDE1024 for an external SLM)."""
        return self.slm.constraints if self.slm is not None else slm_model("SDE1024")

    def show_hologram(self, hologram: Hologram) -> None:
        """Show the hologram (nothing to do for an external SLM)."""
        if self.slm is not None:
            self.slm.show(hologram)

    def upload(self, video: DmdVideo) -> Any:
        """Configure, validate and start the video on the LightCrafter."""
        return self.dmd.upload(video)

    def record(self, video: DmdVideo, acquisition: AcquisitionSettings) -> Recording:
        """Play ``video`` on the LightCrafter's screen while a thread reads the DAQ."""
        daq = self.daq
        daq.configure(acquisition.rate_hz, acquisition.range_v, acquisition.channel)
        blocks: list[Any] = []
        stop = threading.Event()
        errors: list[BaseException] = []

        def reader() -> None:
            try:
                while not stop.is_set():
                    b = daq.read(timeout_s=0.5)
                    if b is not None:
                        blocks.append((time.monotonic(), b))
            except BaseException as exc:  # reported below
                errors.append(exc)

        daq.start()
        thread = threading.Thread(target=reader, name="validation-daq", daemon=True)
        thread.start()
        time.sleep(acquisition.dark_s)
        record = self.port.play(video)
        time.sleep(acquisition.dark_s)
        stop.set()
        thread.join(timeout=5.0)
        daq.stop()
        if errors:
            raise errors[0]
        if not blocks:
            raise BenchError("the DAQ delivered no samples during the video")
        fs = daq.config.rate_hz
        first_mono, first = blocks[0]
        t0 = first_mono - first.samples.size / fs  # host time of sample 0 (block latency ignored)
        samples = np.concatenate([b.samples for _, b in blocks])
        vsync = record.vsync_s
        pb = video.playback
        per = pb.binary_per_video_frame
        k = np.arange(video.n_binary_frames)
        on = record.flip_s + DMD_LATENCY_VSYNCS * vsync - t0
        if pb.mode is PlaybackMode.VSYNC_24:
            duration = video.sequence.timing.period_us * 1e-6
            starts = on[k // per] + (k % per) * duration
        else:
            duration = pb.vsyncs_per_video_frame * vsync
            starts = on[k]
        end = float(on[-1] + pb.vsyncs_per_video_frame * vsync)
        return Recording(samples, fs, starts, duration, (0.0, float(on[0]) - vsync), (end, samples.size / fs),
                         daq.stats.lost_samples)

    def describe(self) -> dict:
        """Which devices, for the report."""
        return {"rig": self.name, "slm": repr(self.slm), "dmd": "LightCrafter4500 (USB)", "daq": repr(self.daq)}

    def close(self) -> None:
        """Close every device."""
        for dev in (self.daq, self.port, self.dmd, self.slm):
            if dev is not None:
                dev.close()


def build_rig(config: RigConfig, optics: BenchOptics | None = None) -> VirtualBench | HardwareRig:
    """The rig described by ``config``: the virtual bench when the DMD is simulated, else the
    hardware rig. Raises RigConfigError naming the key (e.g. an unknown DAQ driver)."""
    real_slm = None
    slm = config.slm
    if slm.kind == "qt":
        from angvel.drivers.slm.qt_slm import QtSLM

        model = slm_model(slm.options.get("model", "SDE1024"))
        real_slm = QtSLM(model, slm.options["screen"], serial=str(slm.options.get("serial", "")),
                         settle_s=float(slm.options.get("settle_s", 0.2)))
    if config.is_virtual:
        return VirtualBench(
            BenchImperfections.named(config.imperfections),
            optics,
            np.random.default_rng(config.seed),
            paced=config.clock == "paced",
            real_slm=real_slm,
        )
    from angvel.drivers.daq import create_driver
    from angvel.drivers.daq.errors import DaqDriverError
    from angvel.drivers.dmd.qt_video import QtVideoPort

    try:
        daq = create_driver(config.daq.kind, **config.daq.options.get("options", {}))
    except DaqDriverError as exc:
        raise RigConfigError(f"daq.kind: {exc}") from exc
    return HardwareRig(real_slm, LightCrafter4500(), QtVideoPort(config.display.options["screen"]), daq)
