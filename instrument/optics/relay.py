"""Computed optics from the SLM to the DMD: SLM plane → Fourier plane → iris → DMD (4f relay).

Model (SLM facts Sec. 1.4 and 2; paper Sec. 3.1, Fig. 3a):

1. SLM plane. The panel reflects u(x, y) = E_in(x, y)·exp(iθ(x, y)), one sample per pixel
   centre, zero outside the active area; θ is the phase the pixels actually produce.
   E_in is normalised to unit power on the panel (Σ|E_in|² = 1 over the pixels).
2. Fourier plane of lens L1 (focal length f1). The field there is the Fourier transform
   G(ν) = Σ u(x, y) e^{−2πi(νx x + νy y)} (x, y in SLM px, referenced to the beam axis),
   computed with scipy.fft on a window zero-padded ``padding`` times; spatial frequency ν
   (cycles/px) sits at ξ = λ f1 ν / pitch.
3. Spatial filter. A circular iris of radius R centred at ν_i passes G(ν) for |ν − ν_i| ≤ R.
4. DMD plane. Lens L2 (f2 = M f1) forms the image u_1(−X/M, −Y/M) (inverted, magnified M),
   evaluated by a matrix Fourier transform (the band-limited inverse transform of the
   filtered spectrum at arbitrary points); the tilt of the +1 order is removed, i.e. the DMD
   is aligned normal to the first-order beam. A defocus Δz of the DMD along that beam
   multiplies the spectrum by the paraxial transfer function exp(−iπ λ Δz |ν'|²), ν' the
   spatial frequency at the DMD (cycles/µm).

Outside the padded window the filtered field is taken as zero (the DFT would repeat it).
With no hologram shown, ~1e-7–1e-6 of the light still reaches the iris (diffraction at the
edges of the panel); below :data:`NO_BEAM_FRACTION` a peak-normalised image is refused.
Not modelled: pixel fill factor and fringing, TN amplitude coupling, lens aberrations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.fft

from angvel.instrument.checks import finite_float, positive_float
from angvel.instrument.sim.grid import Grid

from angvel.instrument.optics.carrier import BlazedCarrier
from angvel.instrument.optics.errors import SlmParameterError, RelayError
from angvel.instrument.optics.fields import InputBeam
from angvel.instrument.optics.slm_models import SLMModel


#: Power at the DMD (fraction of the power on the panel) below which there is no beam to image.
NO_BEAM_FRACTION = 1e-5


@dataclass(frozen=True)
class Telescope4f:
    """The 4f relay from the SLM to the DMD with the iris at the common focus.

    focal_length_1_mm: f1 of lens L1, mm; magnification: M = f2/f1 > 0 (lateral, the image is
    inverted); wavelength_um: λ, µm (HeNe 0.6328); defocus_mm: Δz of the DMD from the image
    plane along the first-order beam, mm (either sign).
    Raises ParameterError for non-positive f1, M, λ or a non-finite defocus.
    """

    focal_length_1_mm: float = 200.0
    magnification: float = 1.0
    wavelength_um: float = 0.6328
    defocus_mm: float = 0.0

    def __post_init__(self) -> None:
        for name in ("focal_length_1_mm", "magnification", "wavelength_um"):
            object.__setattr__(self, name, positive_float(f"telescope.{name}", getattr(self, name)))
        object.__setattr__(self, "defocus_mm", finite_float("telescope.defocus_mm", self.defocus_mm))

    @property
    def focal_length_2_mm(self) -> float:
        """f2 = M·f1, mm."""
        return self.magnification * self.focal_length_1_mm

    def fourier_position_mm(self, nu: float, pitch_um: float) -> float:
        """ξ = λ f1 ν / pitch, mm, of SLM spatial frequency ν (cycles/px) in the iris plane."""
        return self.wavelength_um * self.focal_length_1_mm * nu / pitch_um

    def slm_frequency(self, xi_mm: float, pitch_um: float) -> float:
        """ν = ξ·pitch/(λ f1), cycles per SLM px, of iris-plane position ξ (mm)."""
        return xi_mm * pitch_um / (self.wavelength_um * self.focal_length_1_mm)


@dataclass(frozen=True)
class Iris:
    """Circular spatial filter in the Fourier plane of L1: centre (ξx, ξy) and radius, mm.

    Raises ParameterError for a non-positive radius or a non-finite centre.
    """

    centre_x_mm: float
    centre_y_mm: float
    radius_mm: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre_x_mm", finite_float("iris.centre_x_mm", self.centre_x_mm))
        object.__setattr__(self, "centre_y_mm", finite_float("iris.centre_y_mm", self.centre_y_mm))
        object.__setattr__(self, "radius_mm", positive_float("iris.radius_mm", self.radius_mm))

    @classmethod
    def on_order(
        cls,
        carrier: BlazedCarrier,
        pitch_um: float,
        telescope: Telescope4f,
        order: int = 1,
        radius_fraction: float = 0.5,
    ) -> "Iris":
        """An iris centred on diffraction order ``order`` of ``carrier`` (ξ = order·λ f1 ν/pitch),
        radius ``radius_fraction``·|ξ_1| (½ of the carrier offset by default, facts Sec. 1.4)."""
        nx, ny = carrier.frequency
        frac = positive_float("radius_fraction", radius_fraction)
        pitch = positive_float("pitch_um", pitch_um)
        return cls(
            centre_x_mm=order * telescope.fourier_position_mm(nx, pitch),
            centre_y_mm=order * telescope.fourier_position_mm(ny, pitch),
            radius_mm=frac * telescope.fourier_position_mm(math.hypot(nx, ny), pitch),
        )

    def slm_frequencies(self, pitch_um: float, telescope: Telescope4f) -> tuple[float, float, float]:
        """(νx, νy, R): centre and radius in SLM spatial frequency, cycles/px."""
        return (
            telescope.slm_frequency(self.centre_x_mm, pitch_um),
            telescope.slm_frequency(self.centre_y_mm, pitch_um),
            telescope.slm_frequency(self.radius_mm, pitch_um),
        )


def _padded_length(n: int, padding: float) -> int:
    """Smallest fast FFT length ≥ padding·n with an even margin (so the window stays centred)."""
    m = scipy.fft.next_fast_len(int(math.ceil(padding * n)))
    while (m - n) % 2:
        m = scipy.fft.next_fast_len(m + 1)
    return m


@dataclass(frozen=True, eq=False)
class FourierPlane:
    """The field in the Fourier plane of L1 (module docstring, step 2).

    dft: the DFT F[kr, kc] of the zero-padded window (FFT order; window index (0, 0) as
    origin); nu_x: (Nc,) and nu_y: (Nr,) spatial frequencies, cycles per SLM px, beam frame;
    window: the zero-padded SLM-plane window (a Grid centred on the beam axis, SLM px);
    power: Σ|u|² of the SLM-plane field. G(ν), the transform referenced to the beam axis, is
    G = F·e^{2πi[kr(Nr−1)/(2Nr) + kc(Nc−1)/(2Nc)]} (kr, kc signed bin indices).
    """

    dft: np.ndarray
    nu_x: np.ndarray
    nu_y: np.ndarray
    window: Grid
    power: float

    def _axis_reference(self, iy: np.ndarray, ix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Phase factors (rows, cols) that refer the DFT bins iy, ix to the beam axis."""
        nr, nc = self.dft.shape
        kr = -self.nu_y[iy] * nr
        kc = self.nu_x[ix] * nc
        return (
            np.exp(2j * math.pi * kr * (nr - 1) / (2 * nr)),
            np.exp(2j * math.pi * kc * (nc - 1) / (2 * nc)),
        )

    def passed_power(self, centre: tuple[float, float], radius: float) -> float:
        """Σ|u_1|² of the field passed by an iris (centre (νx, νy), radius R, cycles/px)
        (Parseval: Σ over the iris of |G|²/(Nr Nc))."""
        sub, _, _ = self._iris_block(centre, radius)
        return float(np.sum((sub * sub.conj()).real) / self.dft.size)

    def _iris_block(
        self, centre: tuple[float, float], radius: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(G on the iris' bounding box with zeros outside the iris, Δνx, Δνy)."""
        cx, cy = centre
        ix = np.nonzero(np.abs(self.nu_x - cx) <= radius)[0]
        iy = np.nonzero(np.abs(self.nu_y - cy) <= radius)[0]
        dnx = self.nu_x[ix] - cx
        dny = self.nu_y[iy] - cy
        inside = dnx[None, :] ** 2 + dny[:, None] ** 2 <= radius * radius
        ref_r, ref_c = self._axis_reference(iy, ix)
        sub = self.dft[np.ix_(iy, ix)] * inside * ref_r[:, None] * ref_c[None, :]
        return sub, dnx, dny

    def filtered_field(
        self,
        centre: tuple[float, float],
        radius: float,
        x_px: np.ndarray,
        y_px: np.ndarray,
        defocus_phase_per_nu2: float = 0.0,
    ) -> np.ndarray:
        """u_1(x, y) = (1/(Nr Nc)) Σ_{|ν−ν_i|≤R} G(ν) H(ν − ν_i) e^{2πi (ν−ν_i)·r}: the field
        passed by the iris, with the carrier tilt ν_i removed, at the grid of beam-frame points
        x_px (cols) × y_px (rows), SLM px; complex (len(y), len(x)).

        H = exp(−i·defocus_phase_per_nu2·|ν − ν_i|²) (ν in cycles/px; 0 = in focus).
        Points outside the padded window give 0.
        """
        x = np.asarray(x_px, dtype=np.float64)
        y = np.asarray(y_px, dtype=np.float64)
        sub, dnx, dny = self._iris_block(centre, radius)
        if sub.size == 0:
            return np.zeros((y.size, x.size), dtype=np.complex128)
        if defocus_phase_per_nu2 != 0.0:
            sub = sub * np.exp(-1j * defocus_phase_per_nu2 * (dnx[None, :] ** 2 + dny[:, None] ** 2))
        ex = np.exp(2j * math.pi * np.outer(x, dnx))  # (nx, kx)
        ey = np.exp(2j * math.pi * np.outer(y, dny))  # (ny, ky)
        u = (ey @ sub @ ex.T) / self.dft.size
        inside_x = np.abs(x) <= 0.5 * self.window.width
        inside_y = np.abs(y) <= 0.5 * self.window.height
        return u * (inside_y[:, None] & inside_x[None, :])

    def window_field(
        self, centre: tuple[float, float], radius: float, defocus_phase_per_nu2: float = 0.0
    ) -> np.ndarray:
        """The same field as :meth:`filtered_field`, at every pixel centre of the padded window
        ([row, col]), by one inverse FFT (exact at the sample points)."""
        cx, cy = centre
        nu2 = (self.nu_x[None, :] - cx) ** 2 + (self.nu_y[:, None] - cy) ** 2
        # the DFT is referenced to window index (0, 0), so u[r, c] = ifft2 of the masked DFT
        masked = np.where(nu2 <= radius * radius, self.dft, 0.0)
        if defocus_phase_per_nu2 != 0.0:
            masked = masked * np.exp(-1j * defocus_phase_per_nu2 * nu2)
        u = scipy.fft.ifft2(masked, overwrite_x=True)
        x, y = self.window.pixel_centres()
        u *= np.exp(-2j * math.pi * cy * y)[:, None]
        u *= np.exp(-2j * math.pi * cx * x)[None, :]
        return u


def fourier_plane(field: np.ndarray, grid: Grid, padding: float = 2.0) -> FourierPlane:
    """G(ν) of an SLM-plane field sampled on ``grid`` ([row, col], SLM px), zero-padded
    ``padding`` (≥ 1) times. Raises SlmParameterError for a shape mismatch or padding < 1."""
    u = np.asarray(field, dtype=np.complex128)
    if u.shape != (grid.height, grid.width):
        raise SlmParameterError(
            f"field shape {u.shape} does not match the grid ({grid.height}, {grid.width})"
        )
    pad = finite_float("padding", padding)
    if pad < 1.0:
        raise SlmParameterError(f"padding must be >= 1, got {padding!r}")
    nr = _padded_length(grid.height, pad)
    nc = _padded_length(grid.width, pad)
    r0 = (nr - grid.height) // 2
    c0 = (nc - grid.width) // 2
    buf = np.zeros((nr, nc), dtype=np.complex128)
    buf[r0 : r0 + grid.height, c0 : c0 + grid.width] = u
    kc = scipy.fft.fftfreq(nc, 1.0 / nc)
    kr = scipy.fft.fftfreq(nr, 1.0 / nr)
    return FourierPlane(
        dft=scipy.fft.fft2(buf, overwrite_x=True),
        nu_x=kc / nc,
        nu_y=-kr / nr,
        window=Grid(nc, nr, pixel_pitch_um=grid.pixel_pitch_um),
        power=float(np.sum((u * u.conj()).real)),
    )


@dataclass(frozen=True, eq=False)
class RelayedBeam:
    """The light behind the iris for one displayed SLM phase: the +1 order (if the iris is on it).

    Built by :meth:`FirstOrderRelay.propagate`. fourier: the Fourier-plane field; model,
    telescope, iris: the bench it went through.
    """

    fourier: FourierPlane
    model: SLMModel
    telescope: Telescope4f
    iris: Iris

    def _iris_nu(self) -> tuple[tuple[float, float], float]:
        nx, ny, r = self.iris.slm_frequencies(self.model.pitch_um, self.telescope)
        return (nx, ny), r

    @property
    def efficiency(self) -> float:
        """η = power through the iris / power incident on the panel."""
        centre, r = self._iris_nu()
        return self.fourier.passed_power(centre, r) / self.fourier.power

    def slm_field(self) -> tuple[np.ndarray, Grid]:
        """(E1, window): the filtered field referred back to the SLM plane, carrier removed,
        on the padded window (SLM px; E1 indexed [row, col]); ‖E1‖² = η (unit input power)."""
        centre, r = self._iris_nu()
        return self.fourier.window_field(centre, r), self.fourier.window

    def dmd_field(self, grid: Grid) -> np.ndarray:
        """Complex field at the DMD pixel centres of ``grid`` ([row, col]), scaled so that
        |u|² is the power per DMD pixel (unit power incident on the SLM panel).

        u_DMD(X, Y) = (p_DMD/(M p_SLM))·u_1(−X/M, −Y/M), X, Y = grid coordinates × DMD pitch.
        """
        centre, r = self._iris_nu()
        m = self.telescope.magnification
        pitch = self.model.pitch_um
        xd, yd = grid.pixel_centres()
        xs = -xd * grid.pixel_pitch_um / (m * pitch)
        ys = -yd * grid.pixel_pitch_um / (m * pitch)
        # exp(−iπ λ Δz |ν'|²), ν' = Δν/(M·pitch) cycles/µm, Δz in µm
        dz_um = 1e3 * self.telescope.defocus_mm
        k2 = math.pi * self.telescope.wavelength_um * dz_um / (m * pitch) ** 2
        u = self.fourier.filtered_field(centre, r, xs, ys, defocus_phase_per_nu2=k2)
        return u * (grid.pixel_pitch_um / (m * pitch))

    def dmd_intensity(self, grid: Grid) -> np.ndarray:
        """Intensity at the DMD pixel centres of ``grid`` ([row, col]), peak-normalised to 1.

        Raises RelayError if less than NO_BEAM_FRACTION of the incident power reaches the
        grid (only stray light: no hologram, or the iris is not on its first order).
        """
        u = self.dmd_field(grid)
        intensity = (u * u.conj()).real
        if intensity.sum() < NO_BEAM_FRACTION:
            raise RelayError(
                f"no light beam at the DMD grid: only {intensity.sum():.3g} of the incident power "
                "reaches it (is the iris on the first order of the shown hologram?)"
            )
        return intensity / intensity.max()


@dataclass(frozen=True)
class FirstOrderRelay:
    """The bench from the SLM panel to the DMD: input beam, panel, 4f telescope and iris.

    model: the SLM panel; input_beam: E_in on it; telescope: the 4f relay; iris: the spatial
    filter (e.g. :meth:`Iris.on_order`); padding: zero-padding factor of the Fourier transform.
    """

    model: SLMModel
    input_beam: InputBeam
    telescope: Telescope4f
    iris: Iris
    padding: float = 2.0

    def input_field(self) -> np.ndarray:
        """E_in at the pixel centres ([row, col]), real, normalised to Σ|E_in|² = 1."""
        grid = self.model.grid()
        x, y = grid.pixel_centres()
        xx, yy = np.meshgrid(x * grid.pixel_pitch_um, y * grid.pixel_pitch_um)
        e = self.input_beam.amplitude(xx, yy)
        power = float(np.sum(e * e))
        if power <= 0.0:
            raise SlmParameterError("the input beam puts no light on the SLM panel")
        return e / math.sqrt(power)

    def propagate(self, theta: np.ndarray) -> RelayedBeam:
        """The beam behind the iris when the pixels produce phase θ (rad, [row, col], panel shape).

        Raises SlmParameterError for a wrong shape or non-finite phase.
        """
        t = np.asarray(theta, dtype=np.float64)
        if t.shape != self.model.shape:
            raise SlmParameterError(f"phase shape {t.shape} does not match the panel {self.model.shape}")
        if not np.all(np.isfinite(t)):
            raise SlmParameterError("SLM phase contains non-finite values")
        u = self.input_field() * np.exp(1j * t)
        return RelayedBeam(
            fourier=fourier_plane(u, self.model.grid(), self.padding),
            model=self.model,
            telescope=self.telescope,
            iris=self.iris,
        )
