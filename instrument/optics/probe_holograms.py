"""Hologram diffraction efficiency of a candidate probe beam (paper Sec. 6.3).

A beam-design study compares probes on one bench: the same laser beam on the same SLM, the
same 4f relay to the probe plane. For each probe this module builds the hologram the SLM
would show and reports its efficiency η, the fraction of the light on the panel that ends up
in the probe. The paper's observation (Sec. 6.3, its ref. [21]) is that, at a fixed waist
and a fixed Gaussian input, η falls as |l| grows, because the LG mode overlaps the input less;
:func:`probe_efficiency` reproduces it (``docs/slm.md`` lists the numbers).

Two ways a probe is made:

- **hologram** (petal, ring, superposition, fringe beams): the complex target field U of the
  probe is encoded on a blazed carrier (:func:`~angvel.instrument.optics.hologram.design_hologram`,
  Arrizón encoding, the panel's LUT) and the +1 order is imaged onto the probe plane by the 4f
  relay; η = A²Σ|U|²/(M²Σ|E_in|²) (``Hologram.predicted_efficiency``, SLM facts Sec. 5.4).
  The target is the field, not the intensity: LG modes from
  :func:`~angvel.instrument.optics.fields.lg_mode` (a superposition Σ a_k e^{iα_k} LG_{p_k}^{l_k};
  a petal (LG_p^{|l|} + e^{iα} LG_p^{−|l|})/√2; a ring LG_p^l) and, for the LDV fringes, two
  plane waves under a Gaussian, exp(−ρ²/w0²)·cos(π u/d).
- **direct phase** (random-phase beam): the SLM shows the beam's own random phase (its
  pattern is the far field of that phase, :class:`~angvel.instrument.sim.beams.RandomPhaseBeam`),
  quantised by the panel's LUT; η = the power that reaches the lit disc of the probe (radius
  r_lit) over the power on the panel. This needs a LUT that reaches 2π (or a pattern whose
  phase span fits the stroke); on a limited-stroke panel such as the SDE1024 (0.8π) the same
  field E_in·circ·e^{iθ} can instead be encoded on a carrier (method ``"carrier"``), η then
  being the first-order efficiency times the fraction of the far field in the lit disc.

Units (the mapping of the simulation's px to the SLM plane): a 4f relay of lateral
magnification M = f2/f1 images the SLM onto the probe plane, inverted (180°). A length of L
px in the probe plane (``probe_pitch_um`` µm per px, the DMD grid's 7.637 µm) is
L·probe_pitch/M µm on the SLM. The default M = 93.84 × 7.637 / 1000 ≈ 0.7167 is the
virtual bench's (``BenchOptics``: the paper's w0 = 93.84 px at the probe is a 1000 µm waist at
the SLM, the waist :func:`~angvel.instrument.optics.hologram.petal_hologram` and the validation
runs are designed for), and the laser on the SLM is a fixed Gaussian of w_in = 2500 µm, so
probes are compared on one bench, not each with its own input beam. The target at SLM pixel
(x, y) is the probe field at (−x, −y)·pitch·M/probe_pitch (the inversion: LG_p^l picks up
(−1)^l, which changes no efficiency). A random-phase beam is defined in SLM pixels already
(its probe-plane scale is set by its lit radius), so M does not enter it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from angvel.instrument.checks import finite_float, positive_float
from angvel.instrument.sim.beams import (
    Beam,
    FringeBeam,
    ImageBeam,
    PetalBeam,
    RandomPhaseBeam,
    RingBeam,
    SuperpositionBeam,
)

from angvel.instrument.optics.carrier import BlazedCarrier
from angvel.instrument.optics.encoding import AmplitudeEncoding
from angvel.instrument.optics.errors import PhaseStrokeError, SlmParameterError
from angvel.instrument.optics.fields import InputBeam, lg_mode, overlap_fidelity
from angvel.instrument.optics.hologram import (
    MIN_POWER_ON_PANEL,
    Hologram,
    design_hologram,
    slm_coordinates,
)
from angvel.instrument.optics.lut import PhaseLUT
from angvel.instrument.optics.relay import FirstOrderRelay, Iris, Telescope4f
from angvel.instrument.optics.slm_models import SLMModel

#: The virtual bench's relay magnification M = w0_probe·pitch / w0_SLM = 93.84 px × 7.637 µm
#: / 1000 µm (``BenchOptics`` defaults).
BENCH_MAGNIFICATION = 93.84 * 7.637 / 1000.0
#: The virtual bench's laser waist on the SLM, µm (``BenchOptics.input_waist_um``).
BENCH_INPUT_WAIST_UM = 2500.0

#: How a random-phase beam may be made: its phase shown as is, or its field on a carrier.
RANDOM_PHASE_METHODS = ("auto", "direct", "carrier")


@dataclass(frozen=True)
class ProbeOptics:
    """The bench every probe of a study is made on (module docstring, "Units").

    magnification: M = f2/f1 of the 4f relay from the SLM to the probe plane (> 0);
    probe_pitch_um: µm per simulation px in the probe plane (the DMD grid's 7.637);
    input_waist_um: w_in of the Gaussian laser beam on the SLM, µm; carrier_period_px: Λ of
    the blazed carrier, SLM px (≥ 2; ≥ 8 recommended); carrier_angle: direction of the grating
    vector, rad from +x; focal_length_1_mm, wavelength_um: f1 (mm) and λ (µm) of the relay,
    used only to place the iris when the first order is propagated.
    Raises ParameterError (CarrierError for the carrier) naming the value.
    """

    magnification: float = BENCH_MAGNIFICATION
    probe_pitch_um: float = 7.637
    input_waist_um: float = BENCH_INPUT_WAIST_UM
    carrier_period_px: float = 8.0
    carrier_angle: float = 0.0
    focal_length_1_mm: float = 200.0
    wavelength_um: float = 0.6328

    def __post_init__(self) -> None:
        for name in ("magnification", "probe_pitch_um", "input_waist_um", "focal_length_1_mm", "wavelength_um"):
            object.__setattr__(self, name, positive_float(f"optics.{name}", getattr(self, name)))
        object.__setattr__(self, "carrier_angle", finite_float("optics.carrier_angle", self.carrier_angle))
        BlazedCarrier(self.carrier_period_px, self.carrier_angle)  # raises CarrierError for a bad period

    @property
    def slm_um_per_probe_px(self) -> float:
        """µm on the SLM per px of the probe plane: probe_pitch / M."""
        return self.probe_pitch_um / self.magnification

    @property
    def carrier(self) -> BlazedCarrier:
        """The blazed carrier of the holograms."""
        return BlazedCarrier(self.carrier_period_px, self.carrier_angle)

    @property
    def telescope(self) -> Telescope4f:
        """The 4f relay (f1, M, λ)."""
        return Telescope4f(self.focal_length_1_mm, self.magnification, self.wavelength_um)

    def input_beam(self) -> InputBeam:
        """The laser beam on the SLM."""
        return InputBeam(self.input_waist_um)

    def describe(self) -> dict:
        """Parameters as a plain dict."""
        return {
            "magnification": self.magnification,
            "probe_pitch_um": self.probe_pitch_um,
            "input_waist_um": self.input_waist_um,
            "carrier_period_px": self.carrier_period_px,
            "carrier_angle_rad": self.carrier_angle,
        }


@dataclass(frozen=True, eq=False)
class ProbeHologramReport:
    """How efficiently the SLM makes one probe.

    kind: the beam's ``describe()["kind"]``; method: ``"hologram"`` (target field on a
    carrier), ``"carrier"`` (a random-phase field on a carrier) or ``"direct"`` (a random
    phase shown as is); efficiency: η, fraction of the light on the panel that reaches the
    probe — the ideal +1 order A²Σ|U|²/(M²Σ|E_in|²) for a hologram, the power in the lit disc
    for a random-phase beam; first_order_efficiency: the fraction in the useful beam before any
    lit-disc cut (equal to η for holograms; the aperture's transmission (direct) or the +1
    order (carrier) for a random phase); lit_fraction: η / first_order_efficiency;
    on_panel: fraction of the target's power that falls on the panel (1 for a random phase,
    whose pattern lies inside the panel); slm_waist_um: the target's waist at the SLM, µm (the
    common w0 of LG modes, the fringe envelope; None for a random phase); input_waist_um:
    w_in, µm; hologram: the Hologram shown (None for the direct method); shown_phase: the
    LUT-quantised phase on the beam's patch, rad (direct method only); relayed_efficiency:
    power through the iris around the +1 order computed through the SLM → Fourier plane →
    iris optics from the gray levels (only with ``propagate=True``, hologram methods); fidelity:
    overlap F of that first order with the target (same condition).
    """

    kind: str
    method: str
    efficiency: float
    first_order_efficiency: float
    lit_fraction: float
    on_panel: float
    slm_waist_um: float | None
    input_waist_um: float
    hologram: Hologram | None = None
    shown_phase: np.ndarray | None = None
    relayed_efficiency: float | None = None
    fidelity: float | None = None

    def describe(self) -> dict:
        """The numbers as a plain dict (no arrays)."""
        d = {
            "kind": self.kind,
            "method": self.method,
            "efficiency": self.efficiency,
            "first_order_efficiency": self.first_order_efficiency,
            "lit_fraction": self.lit_fraction,
            "on_panel": self.on_panel,
            "slm_waist_um": self.slm_waist_um,
            "input_waist_um": self.input_waist_um,
        }
        if self.relayed_efficiency is not None:
            d["relayed_efficiency"] = self.relayed_efficiency
        if self.fidelity is not None:
            d["fidelity"] = self.fidelity
        return d


# --- target fields in the probe plane ----------------------------------------------------------


def probe_field(beam: Beam, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The complex probe-plane field whose |·|² is ``beam``'s pattern, at beam-frame points
    (x, y), px (module docstring): LG modes of unit power in px units, the fringe field
    exp(−ρ²/w0²)·cos(π u/d). |probe_field|² ∝ ``beam.intensity``.

    Raises SlmParameterError for a beam whose field is not known from its description (an
    image beam has an intensity only; a random-phase beam's field lives in the SLM plane).
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if isinstance(beam, PetalBeam):
        al = abs(beam.l)
        return (lg_mode(beam.p, al, beam.w0, x, y)
                + np.exp(1j * beam.phase) * lg_mode(beam.p, -al, beam.w0, x, y)) / math.sqrt(2.0)
    if isinstance(beam, RingBeam):
        return lg_mode(beam.p, beam.l, beam.w0, x, y)
    if isinstance(beam, SuperpositionBeam):
        out = np.zeros(np.broadcast(x, y).shape, dtype=np.complex128)
        for m in beam.modes:
            if m.weight > 0:
                out += m.weight * np.exp(1j * m.phase) * lg_mode(m.p, m.l, beam.w0, x, y)
        return out
    if isinstance(beam, FringeBeam):
        u = x * math.cos(beam.angle) + y * math.sin(beam.angle)
        env = np.exp(-(x * x + y * y) / (beam.w0 * beam.w0))
        return (env * np.cos(math.pi * u / beam.fringe_spacing)).astype(np.complex128)
    if isinstance(beam, ImageBeam):
        raise SlmParameterError(
            f"image beam {beam.source!r} has an intensity but no phase: its hologram needs the field"
        )
    if isinstance(beam, RandomPhaseBeam):
        raise SlmParameterError("a random-phase beam is made from its SLM phase, not from a probe-plane field")
    raise SlmParameterError(f"no target field is known for a {type(beam).__name__}")


def probe_field_power(beam: Beam) -> float:
    """∫|probe_field|² over the plane, px² × (field unit)²: Σ a_k² for LG modes (orthonormal,
    distinct (l, p)), 1 for a petal or ring, (πw0²/4)(1 + e^{−π²w0²/(2d²)}) for fringes.
    Raises SlmParameterError as :func:`probe_field`."""
    if isinstance(beam, (PetalBeam, RingBeam)):
        return 1.0
    if isinstance(beam, SuperpositionBeam):
        return float(sum(m.weight * m.weight for m in beam.modes))
    if isinstance(beam, FringeBeam):
        w, d = beam.w0, beam.fringe_spacing
        return 0.25 * math.pi * w * w * (1.0 + math.exp(-(math.pi * w / d) ** 2 / 2.0))
    probe_field(beam, np.zeros(1), np.zeros(1))  # raises the reason
    raise SlmParameterError(f"no target field is known for a {type(beam).__name__}")


def _target_waist_px(beam: Beam) -> float:
    return float(beam.w0)  # type: ignore[attr-defined]


# --- the report --------------------------------------------------------------------------------


def probe_efficiency(
    beam: Beam,
    model: SLMModel,
    optics: ProbeOptics | None = None,
    *,
    encoding: AmplitudeEncoding | None = None,
    lut: PhaseLUT | None = None,
    random_phase: str = "auto",
    propagate: bool = False,
) -> ProbeHologramReport:
    """The hologram that makes ``beam`` on panel ``model`` and its diffraction efficiency η.

    beam: a petal, ring, superposition, fringe or random-phase beam (px of the probe plane);
    model: the SLM panel (e.g. ``slm_model("SDE1024")``, or ``.cropped(...)`` for speed);
    optics: the bench (default :class:`ProbeOptics`: the virtual bench's M and laser);
    encoding, lut: as :func:`~angvel.instrument.optics.hologram.design_hologram` (default the
    J1 encoding for the LUT's stroke, the model's LUT); random_phase: ``"direct"`` (show the
    phase), ``"carrier"`` (encode the field on the carrier) or ``"auto"`` (direct if the LUT
    reaches 2π, else carrier); propagate: also run the gray levels through the SLM → Fourier
    plane → iris optics (:class:`~angvel.instrument.optics.relay.FirstOrderRelay`) for the
    relayed efficiency and the fidelity of the first order (hologram methods; costs two
    padded FFTs of the panel).

    Raises SlmParameterError for an image beam, an input beam not wider than the target waist
    (U/E_in would grow without bound), a target with less than 99 % of its power on the panel,
    a random-phase patch larger than the panel, a LUT whose levels do not match the panel or an
    unknown method; PhaseStrokeError when a
    random phase cannot be shown directly with the LUT's stroke; CarrierError when the carrier
    does not separate the orders for this target (the message gives the period to use).
    """
    optics = ProbeOptics() if optics is None else optics
    if not isinstance(optics, ProbeOptics):
        raise SlmParameterError(f"optics must be a ProbeOptics, got {optics!r}")
    if random_phase not in RANDOM_PHASE_METHODS:
        raise SlmParameterError(f"random_phase must be one of {RANDOM_PHASE_METHODS}, got {random_phase!r}")
    lut = model.default_lut() if lut is None else lut
    if isinstance(beam, RandomPhaseBeam):
        method = random_phase
        if method == "auto":
            method = "direct" if lut.covers_full_cycle() else "carrier"
        if method == "direct":
            return _direct_random_phase(beam, model, lut)
        return _carrier_random_phase(beam, model, optics, encoding, lut, propagate)
    return _lg_or_fringe(beam, model, optics, encoding, lut, propagate)


def _lg_or_fringe(
    beam: Beam,
    model: SLMModel,
    optics: ProbeOptics,
    encoding: AmplitudeEncoding | None,
    lut: PhaseLUT,
    propagate: bool,
) -> ProbeHologramReport:
    total = probe_field_power(beam)  # raises for beams without a known field
    w0_um = _target_waist_px(beam) * optics.slm_um_per_probe_px
    input_beam = optics.input_beam()
    if input_beam.waist_um <= w0_um:
        raise SlmParameterError(
            f"input beam waist w_in = {input_beam.waist_um:g} um must exceed the target waist at the SLM "
            f"w0 = {w0_um:g} um (w0 = {_target_waist_px(beam):g} px × {optics.slm_um_per_probe_px:.4g} um/px): "
            "U/E_in is unbounded otherwise; use w_in ≳ 2 w0 or a larger magnification"
        )
    px_per_slm_px = model.pitch_um / optics.slm_um_per_probe_px  # probe px per SLM px
    xx, yy = slm_coordinates(model)
    target = probe_field(beam, -xx * px_per_slm_px, -yy * px_per_slm_px)
    on_panel = float(np.sum((target * target.conj()).real)) * px_per_slm_px**2 / total
    kind = str(beam.describe()["kind"])
    if on_panel < MIN_POWER_ON_PANEL:
        w, h = model.aperture_mm
        raise SlmParameterError(
            f"the {kind} target (w0 = {w0_um:g} um at the SLM) does not fit the {model.name} panel "
            f"({w:.2f} x {h:.2f} mm): only {100 * on_panel:.1f} % of its power falls on it; "
            "use a smaller waist or a smaller magnification"
        )
    meta = {"target": kind, "w0_um": f"{w0_um:g}", "input_waist_um": f"{input_beam.waist_um:g}"}
    meta.update({f"beam_{k}": str(v) for k, v in beam.describe().items() if k != "kind"})
    holo = design_hologram(target, model, input_beam, optics.carrier, encoding, lut, meta)
    relayed = fidelity = None
    if propagate:
        relayed, fidelity = _relay(holo, model, input_beam, optics, target)
    eta = holo.predicted_efficiency
    return ProbeHologramReport(
        kind=kind, method="hologram", efficiency=eta, first_order_efficiency=eta, lit_fraction=1.0,
        on_panel=min(on_panel, 1.0), slm_waist_um=w0_um, input_waist_um=input_beam.waist_um,
        hologram=holo, relayed_efficiency=relayed, fidelity=fidelity,
    )


def _relay(
    holo: Hologram, model: SLMModel, input_beam: InputBeam, optics: ProbeOptics, target: np.ndarray
) -> tuple[float, float]:
    """(power through the iris, F of the filtered first order with the target)."""
    telescope = optics.telescope
    iris = Iris.on_order(holo.carrier, model.pitch_um, telescope)
    relayed = FirstOrderRelay(model, input_beam, telescope, iris).propagate(holo.lut.phase(holo.gray))
    e1, window = relayed.slm_field()
    padded = np.zeros(e1.shape, dtype=np.complex128)
    r0 = (window.height - model.height) // 2
    c0 = (window.width - model.width) // 2
    padded[r0 : r0 + model.height, c0 : c0 + model.width] = target
    return relayed.efficiency, overlap_fidelity(padded, e1)


def _patch_origin(beam: RandomPhaseBeam, model: SLMModel) -> tuple[int, int]:
    """(row, col) of the patch's top-left pixel on the panel (patch centred to ½ px)."""
    p = beam.patch_size
    if p > model.width or p > model.height:
        raise SlmParameterError(
            f"the random-phase patch ({p} x {p} SLM px, aperture {beam.aperture:g} px) does not fit the "
            f"{model.name} panel ({model.width} x {model.height} px)"
        )
    return (model.height - p) // 2, (model.width - p) // 2


def _panel_input_power(beam: RandomPhaseBeam, model: SLMModel, origin: tuple[int, int]) -> float:
    """Σ|E_in|² over the panel's pixels, E_in = exp(−ρ²/w_in²) about the patch centre."""
    half = (beam.patch_size - 1) // 2
    w2 = beam.input_waist * beam.input_waist
    cols = np.arange(model.width, dtype=np.float64) - (origin[1] + half)
    rows = np.arange(model.height, dtype=np.float64) - (origin[0] + half)
    return float(np.sum(np.exp(-2.0 * cols * cols / w2)) * np.sum(np.exp(-2.0 * rows * rows / w2)))


def _direct_random_phase(beam: RandomPhaseBeam, model: SLMModel, lut: PhaseLUT) -> ProbeHologramReport:
    if lut.levels != model.levels:
        raise SlmParameterError(
            f"LUT has {lut.levels} levels but {model.name} has {model.levels} ({model.bit_depth}-bit)"
        )
    origin = _patch_origin(beam, model)
    theta = beam.slm_phase()
    if lut.covers_full_cycle():
        shown = lut.phase(lut.gray(theta, wrap=True))
    else:
        lit = beam.input_amplitude() > 0
        lo, hi = float(theta[lit].min()), float(theta[lit].max())
        if hi - lo > lut.stroke:
            raise PhaseStrokeError(
                f"the random phase spans {hi - lo:.3f} rad ({(hi - lo) / math.pi:.2f}π) over the aperture, but "
                f"the {model.name} LUT spans only {lut.stroke:.3f} rad ({lut.stroke / math.pi:.2f}π) and cannot wrap: "
                "use random_phase='carrier', a panel with a 2π stroke, or a smaller phase_std"
            )
        shown = lut.phase(lut.gray(theta - lo, wrap=False))
    shown = np.asarray(shown, dtype=np.float64)
    shown.setflags(write=False)
    panel = _panel_input_power(beam, model, origin)
    through = float(np.sum(beam.input_amplitude() ** 2))
    lit_power = beam.lit_power(shown)
    return ProbeHologramReport(
        kind="random_phase", method="direct", efficiency=lit_power / panel,
        first_order_efficiency=through / panel, lit_fraction=lit_power / through, on_panel=1.0,
        slm_waist_um=None, input_waist_um=beam.input_waist * model.pitch_um, shown_phase=shown,
    )


def _carrier_random_phase(
    beam: RandomPhaseBeam,
    model: SLMModel,
    optics: ProbeOptics,
    encoding: AmplitudeEncoding | None,
    lut: PhaseLUT,
    propagate: bool,
) -> ProbeHologramReport:
    r0, c0 = _patch_origin(beam, model)
    p = beam.patch_size
    input_beam = InputBeam(beam.input_waist * model.pitch_um)
    xx, yy = slm_coordinates(model)
    e_in = input_beam.amplitude(xx * model.pitch_um, yy * model.pitch_um)
    # relative target s = circ·e^{iθ} on the patch, U = s·E_in (the input centred on the panel,
    # within ½ px of the patch centre)
    rel = np.zeros(model.shape, dtype=np.complex128)
    field = beam.slm_field()
    amp = beam.input_amplitude()
    rel[r0 : r0 + p, c0 : c0 + p] = np.where(amp > 0, field / np.where(amp > 0, amp, 1.0), 0.0)
    target = rel * e_in
    meta = {"target": "random_phase", "input_waist_um": f"{input_beam.waist_um:g}"}
    meta.update({f"beam_{k}": str(v) for k, v in beam.describe().items() if k != "kind"})
    holo = design_hologram(target, model, input_beam, optics.carrier, encoding, lut, meta)
    ideal = beam.slm_field()
    lit_fraction = beam.lit_power() / float(np.sum((ideal * ideal.conj()).real))
    relayed = fidelity = None
    if propagate:
        relayed, fidelity = _relay(holo, model, input_beam, optics, target)
    first = holo.predicted_efficiency
    return ProbeHologramReport(
        kind="random_phase", method="carrier", efficiency=first * lit_fraction,
        first_order_efficiency=first, lit_fraction=lit_fraction, on_panel=1.0, slm_waist_um=None,
        input_waist_um=input_beam.waist_um, hologram=holo, relayed_efficiency=relayed, fidelity=fidelity,
    )
