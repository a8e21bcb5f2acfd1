"""A scene from a camera image of the probe beam, so that a lab trains on the beam it has.

Steps (:func:`analyze_beam_image`, then :func:`scene_from_image`):

1. the dark frame is subtracted when given, then the background (median of the image's outer
   5 % frame); the noise σ is 1.4826 × the frame's median absolute deviation. Values below
   :data:`NOISE_FLOOR` σ cannot be told from noise and are set to 0 (counted): kept, the
   rectified noise would add a pedestal of ≈ 0.4 σ everywhere, which a particle's disc sums;
2. the image is judged usable — not saturated (pixels at the sensor's full scale), peak SNR
   ≥ :data:`MIN_SNR`, the beam not cut by the image border (edge ≤ :data:`MAX_EDGE` of the peak);
3. the centre is the intensity centroid above 5 % of the peak; the ring radius is the peak of
   the azimuthally averaged profile; on that ring the azimuthal spectrum gives the number of
   petals m (the strongest harmonic), so l = m/2, with the petal contrast 2|c_m|/c_0 and the
   dominance of c_m over the next harmonic checked; the orientation is that of a petal centre;
4. the scale is the camera pitch over the magnification and the scene grid's pitch (simulation
   px per camera px); the image is recentred and rotated (one bilinear resampling) so that a
   petal is centred at φ = 0 as in the paper scene, and the paper's φ training range applies.

The scene is the template scene (default ``paper``) with its beam replaced by the image
(``beam.kind = "image"`` with the number of Gaussians the fit may use, ``2|l|``, and the petal
radius r_p = ring radius·sqrt((|l| + 1)/|l|) that bounds the training orbits as for an LG beam).
Frames: image arrays are [row, col] with row 0 at the top; the beam frame has y up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import ndimage

from angvel.instrument.errors import SceneError

#: Least peak signal-to-noise ratio of a usable image.
MIN_SNR = 20.0
#: Largest intensity on the image border, as a fraction of the peak, for an uncut beam.
MAX_EDGE = 0.02
#: Least petal contrast 2|c_m|/c_0 on the ring for petals to count as found.
MIN_CONTRAST = 0.3
#: Least ratio of the strongest azimuthal harmonic to the next one.
MIN_DOMINANCE = 2.0
#: Intensities below this many noise σ are set to 0 (indistinguishable from noise).
NOISE_FLOOR = 3.0
#: Fraction of pixels at full scale above which an integer image counts as saturated.
MAX_SATURATED = 1e-4


class BeamImageError(SceneError):
    """A camera image cannot be made into a scene (unreadable, saturated, too noisy, the beam
    cut by the border, no petals found, l inconsistent with what was asked)."""


@dataclass(frozen=True)
class BeamImageReport:
    """What :func:`analyze_beam_image` found.

    centre_rc: centroid (row, col), camera px; ring_radius: camera px; l: petal index |l|;
    contrast: petal contrast on the ring; dominance: strongest harmonic over the next;
    orientation: angle of a petal centre, rad counter-clockwise from +x (beam frame, y up);
    snr: peak over noise σ; noise: σ, image units; saturated_fraction; clipped_fraction:
    pixels set to 0 (below the noise floor); edge: largest border intensity / peak;
    scale: simulation px per camera px; problems: why the image is not usable (empty if usable).
    """

    centre_rc: tuple[float, float]
    ring_radius: float
    l: int
    contrast: float
    dominance: float
    orientation: float
    snr: float
    noise: float
    saturated_fraction: float
    clipped_fraction: float
    edge: float
    scale: float
    image: np.ndarray = field(repr=False)
    problems: tuple[str, ...] = ()

    @property
    def usable(self) -> bool:
        """True when nothing is wrong with the image."""
        return not self.problems

    def summary(self) -> str:
        """One paragraph a user reads."""
        r, c = self.centre_rc
        lines = [
            f"centre (row {r:.1f}, col {c:.1f}) camera px; ring radius {self.ring_radius:.1f} camera px "
            f"= {self.ring_radius * self.scale:.1f} px of the scene grid",
            f"l = {self.l} ({2 * self.l} petals, contrast {self.contrast:.2f}, harmonic dominance "
            f"{self.dominance:.1f}); a petal at {math.degrees(self.orientation):.2f}°",
            f"peak SNR {self.snr:.0f} (noise σ {self.noise:.3g}); border {100 * self.edge:.2f} % of the peak; "
            f"saturated {100 * self.saturated_fraction:.3f} %; set to 0 below the noise floor {100 * self.clipped_fraction:.1f} %",
        ]
        lines += [f"problem: {p}" for p in self.problems]
        return "\n".join(lines)


def load_beam_image(path: str | Path) -> np.ndarray:
    """A 2-D image from a ``.npy`` array or a PNG/TIFF file (colour converted to its mean over
    channels). Raises BeamImageError for an unreadable file or a non-2-D array."""
    p = Path(path)
    try:
        if p.suffix.lower() == ".npy":
            img = np.load(p, allow_pickle=False)
        else:
            from PIL import Image

            with Image.open(p) as im:
                img = np.asarray(im)
    except (OSError, ValueError) as exc:
        raise BeamImageError(f"beam image {str(p)!r} could not be read: {exc}") from exc
    if img.ndim == 3:
        img = img[..., :3].mean(axis=2) if img.shape[2] >= 3 else img[..., 0]
    if img.ndim != 2 or min(img.shape) < 16:
        raise BeamImageError(f"beam image {str(p)!r} must be a 2-D image of at least 16 × 16, got shape {img.shape}")
    return img


def _full_scale(img: np.ndarray) -> float | None:
    if np.issubdtype(img.dtype, np.integer):
        return float(np.iinfo(img.dtype).max)
    return None


def analyze_beam_image(
    image: np.ndarray,
    camera_pitch_um: float,
    *,
    dark: np.ndarray | None = None,
    magnification: float = 1.0,
    grid_pitch_um: float = 7.637,
    expected_l: int | None = None,
) -> BeamImageReport:
    """Analyse a camera image of a petal probe (module docstring).

    camera_pitch_um: camera pixel pitch, µm; magnification: of the imaging onto the camera
    (the beam at the DMD plane is the camera image divided by it); grid_pitch_um: the scene
    grid's pitch, µm; expected_l: if given, an l that differs is a problem.
    Raises BeamImageError for a non-2-D or non-finite image, a dark frame of another shape,
    or non-positive pitches. An unusable image is reported, not raised (``problems``).
    """
    for name, v in (("camera_pitch_um", camera_pitch_um), ("magnification", magnification), ("grid_pitch_um", grid_pitch_um)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise BeamImageError(f"{name} must be a finite number > 0, got {v!r}")
    raw = np.asarray(image)
    if raw.ndim != 2 or min(raw.shape) < 16:
        raise BeamImageError(f"the beam image must be 2-D and at least 16 × 16, got shape {raw.shape}")
    img = raw.astype(np.float64)
    if not np.all(np.isfinite(img)):
        raise BeamImageError("the beam image contains non-finite values")
    full = _full_scale(raw)
    saturated = float(np.mean(raw >= full)) if full is not None else 0.0
    if dark is not None:
        d = np.asarray(dark, dtype=np.float64)
        if d.shape != img.shape:
            raise BeamImageError(f"the dark frame has shape {d.shape}, the image {img.shape}")
        img = img - d
    h, w = img.shape
    b = max(2, int(0.05 * min(h, w)))
    border = np.concatenate([img[:b].ravel(), img[-b:].ravel(), img[b:-b, :b].ravel(), img[b:-b, -b:].ravel()])
    background = float(np.median(border))
    img = img - background
    noise = 1.4826 * float(np.median(np.abs(border - background)))
    floor = NOISE_FLOOR * noise
    clipped = float(np.mean(img < floor))
    img = np.where(img < floor, 0.0, img)  # intensity is non-negative; below the floor it is noise
    peak = float(img.max())
    problems: list[str] = []
    if peak <= 0:
        raise BeamImageError("the beam image is dark after the background is subtracted")
    if saturated > MAX_SATURATED:
        problems.append(
            f"saturated: {100 * saturated:.3f} % of the pixels are at the sensor's full scale ({full:g}); lower the exposure or the laser power"
        )
    snr = peak / noise if noise > 0 else math.inf
    if snr < MIN_SNR:
        problems.append(f"too noisy: peak SNR {snr:.1f} < {MIN_SNR:g}; average frames or raise the exposure")
    edge = float(max(img[0].max(), img[-1].max(), img[:, 0].max(), img[:, -1].max())) / peak
    if edge > MAX_EDGE:
        problems.append(
            f"the beam is cut by the image border ({100 * edge:.1f} % of the peak on the border > {100 * MAX_EDGE:g} %); centre it or image a wider field"
        )
    rows, cols = np.indices(img.shape, dtype=np.float64)
    lit = np.where(img > 0.05 * peak, img, 0.0)
    total = lit.sum()
    rc = (float((rows * lit).sum() / total), float((cols * lit).sum() / total))
    # azimuthal average: radius of the ring
    rad = np.hypot(rows - rc[0], cols - rc[1])
    nbins = int(min(h, w) / 2)
    prof = ndimage.mean(img, labels=np.minimum(rad.astype(int), nbins), index=np.arange(nbins))
    ring = float(np.argmax(prof))
    ring = max(ring, 2.0)
    # azimuthal spectrum on the ring (beam frame: x = col − c, y = c_row − row)
    n_az = 1024
    ang = 2 * np.pi * np.arange(n_az) / n_az
    on_ring = ndimage.map_coordinates(img, (rc[0] - ring * np.sin(ang), rc[1] + ring * np.cos(ang)), order=1, mode="nearest")
    spec = np.fft.rfft(on_ring) / n_az
    amp = np.abs(spec)
    harmonics = amp[1:65]
    m = int(np.argmax(harmonics)) + 1
    contrast = float(2 * amp[m] / amp[0]) if amp[0] > 0 else 0.0
    others = np.delete(harmonics, m - 1)
    dominance = float(amp[m] / others.max()) if others.max() > 0 else math.inf
    l_found = m // 2
    if contrast < MIN_CONTRAST or dominance < MIN_DOMINANCE:
        problems.append(
            f"no petals found on the ring (strongest harmonic m = {m}: contrast {contrast:.2f} < {MIN_CONTRAST:g} "
            f"or dominance {dominance:.1f} < {MIN_DOMINANCE:g}); is this a petal beam?"
        )
    elif m % 2:
        problems.append(f"an odd number of petals ({m}) cannot come from a ±l superposition")
    if expected_l is not None and l_found != abs(int(expected_l)):
        problems.append(f"l = {l_found} was found ({m} petals) but l = {abs(int(expected_l))} was expected")
    # a petal centre: intensity ∝ 1 + cos(m(φ − φ0)) ⇒ c_m ∝ e^{−i m φ0}
    orientation = float((-np.angle(spec[m]) / m) % (2 * np.pi / m)) if m else 0.0
    scale = camera_pitch_um / (magnification * grid_pitch_um)
    return BeamImageReport(
        centre_rc=rc, ring_radius=ring, l=l_found, contrast=contrast, dominance=dominance,
        orientation=orientation, snr=float(snr), noise=noise, saturated_fraction=saturated,
        clipped_fraction=clipped, edge=edge, scale=float(scale), image=img, problems=tuple(problems),
    )


def centred_beam_image(report: BeamImageReport) -> np.ndarray:
    """The analysed image resampled so that the centroid is at the image centre and a petal is
    centred at φ = 0 (one bilinear resampling; outside the camera frame the intensity is 0)."""
    img = report.image
    h, w = img.shape
    side = int(2 * math.ceil(min(h, w) / 2)) + 1  # odd: the centre is a pixel centre
    c_out = (side - 1) / 2.0
    th = report.orientation
    # output pixel (r, c) ↦ beam frame (x, y) = (c − c_out, c_out − r), rotated by +th into the
    # camera frame, then camera (row, col) = (rc_row − y', rc_col + x')
    cos, sin = math.cos(th), math.sin(th)
    matrix = np.array([[cos, -sin], [sin, cos]])
    offset = np.array(report.centre_rc) - matrix @ np.array([c_out, c_out])
    out = ndimage.affine_transform(img, matrix, offset=offset, output_shape=(side, side), order=1, mode="constant", cval=0.0)
    return np.maximum(out, 0.0)


def scene_from_image(
    report: BeamImageReport, out: str | Path, *, template: str | Path = "paper", name: str | None = None,
) -> Path:
    """Write ``out`` (a scene TOML) and its beam image ``<out stem>.beam.npy`` beside it from a
    usable ``report``; returns the scene file's path.

    Raises BeamImageError listing the problems of an unusable image, or if the template's beam
    is not a petal beam whose l the image must match.
    """
    from angvel.instrument.sim.scene import load_scene, scene_toml

    if not report.usable:
        raise BeamImageError("the beam image is not usable:\n  " + "\n  ".join(report.problems))
    out = Path(out)
    base = load_scene(template)
    d = base.to_dict()
    t_l = d["beam"].get("l")
    if t_l is not None and abs(int(t_l)) != report.l:
        raise BeamImageError(
            f"the template scene {base.name!r} has l = {abs(int(t_l))} but the image shows l = {report.l}: "
            "its training ranges (φ in particular) are made for its own l; choose a template with the image's l"
        )
    centred = centred_beam_image(report)
    npy = out.with_name(out.stem + ".beam.npy")
    np.save(npy, centred)
    ring_px = report.ring_radius * report.scale
    l = report.l
    d["name"] = name or out.stem
    d["description"] = (
        f"{base.name} scene with the beam from a camera image: l = {l}, ring radius {ring_px:.1f} px, "
        f"peak SNR {report.snr:.0f}"
    )
    d["beam"] = {
        "kind": "image", "path": npy.name, "scale": report.scale, "gaussians": 2 * l,
        "petal_radius": ring_px * math.sqrt((l + 1) / l),
    }
    header = (
        f"Made by angvel scene from-image: {report.summary()}\n"
        "The beam image beside this file is background-subtracted, recentred and rotated so that a\n"
        "petal is centred at phi = 0; lengths in px of the scene grid."
    )
    out.write_text(scene_toml(d, header))
    load_scene(out)  # the file must load: it is checked here, not by the user's next command
    return out
