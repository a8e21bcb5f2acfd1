"""What makes the virtual bench differ from the ideal, and its optical layout: the imperfect
input beam, the panel's bit depth, the detector's noise levels (:class:`BenchImperfections`);
the SLM → DMD optics and the photodetector's gain (:class:`BenchOptics`); the bench's
simulated SLM built from them; the beam's power on each DMD mirror."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from angvel.drivers.daq.sim.photodetector import DARK_V, DetectorNoise
from angvel.drivers.slm.simulated import SimulatedSLM
from angvel.instrument.checks import nonnegative_float, positive_float
from angvel.instrument.errors import ParameterError
from angvel.instrument.optics.carrier import BlazedCarrier
from angvel.instrument.optics.dmd_geometry import BeamOnDmd
from angvel.instrument.optics.fields import InputBeam
from angvel.instrument.optics.relay import Iris, Telescope4f
from angvel.instrument.optics.slm_models import SLMModel, slm_model
from angvel.instrument.sim.grid import Grid
from scipy import ndimage


@dataclass(frozen=True)
class BenchImperfections:
    """What makes the virtual bench differ from the ideal (module docstring).

    input_ellipticity: ε = w_y/w_x of the laser beam on the SLM; input_halo_fraction: power
    fraction in a round halo of waist ``input_halo_waist_ratio``·w_in; slm_bit_depth: gray
    levels of the panel (8 = SDE1024; 16 ≈ continuous phase); rin_per_rthz: white relative
    intensity noise, 1/√Hz (one-sided); noise_v_per_rthz: white detector noise, V/√Hz;
    power_drift_rms: 1/f-ish relative laser-power drift, rms; offset_drift_rms_v: 1/f-ish
    drift of the dark level, V rms (the last four are the photodetector's
    :class:`~angvel.drivers.daq.sim.photodetector.DetectorNoise`, :attr:`detector_noise`).
    Raises ParameterError for negative values.
    """

    input_ellipticity: float = 1.15
    input_halo_fraction: float = 0.128
    input_halo_waist_ratio: float = 3.0
    slm_bit_depth: int = 8
    rin_per_rthz: float = DetectorNoise.rin_per_rthz
    noise_v_per_rthz: float = DetectorNoise.noise_v_per_rthz
    power_drift_rms: float = DetectorNoise.power_drift_rms
    offset_drift_rms_v: float = DetectorNoise.offset_drift_rms_v

    def __post_init__(self) -> None:
        positive_float("input_ellipticity", self.input_ellipticity)
        nonnegative_float("input_halo_fraction", self.input_halo_fraction)
        positive_float("input_halo_waist_ratio", self.input_halo_waist_ratio)
        for name in ("rin_per_rthz", "noise_v_per_rthz", "power_drift_rms", "offset_drift_rms_v"):
            nonnegative_float(name, getattr(self, name))
        if self.slm_bit_depth not in range(1, 17):
            raise ParameterError(f"slm_bit_depth must be 1..16, got {self.slm_bit_depth!r}")

    @classmethod
    def default(cls) -> BenchImperfections:
        """The documented defaults (module docstring)."""
        return cls()

    @classmethod
    def none(cls) -> BenchImperfections:
        """An ideal bench: Gaussian beam, 16-bit phase levels, noiseless detector."""
        return cls(1.0, 0.0, 3.0, 16, 0.0, 0.0, 0.0, 0.0)

    @classmethod
    def named(cls, name: str) -> BenchImperfections:
        """``"default"`` or ``"none"``. Raises ParameterError otherwise."""
        if name == "default":
            return cls.default()
        if name == "none":
            return cls.none()
        raise ParameterError(f"imperfections must be 'default' or 'none', got {name!r}")

    @property
    def detector_noise(self) -> DetectorNoise:
        """The photodetector's noise levels of these imperfections."""
        return DetectorNoise(self.rin_per_rthz, self.noise_v_per_rthz, self.power_drift_rms, self.offset_drift_rms_v)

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
    dark_v: float = DARK_V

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
