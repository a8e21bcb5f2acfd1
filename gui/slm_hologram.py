"""What the lab window's SLM panel does with a hologram, without Qt: design it for the rig's
scene, load it from a PNG, show it on the SLM, read it back and compare.

- :func:`scene_hologram`: the petal hologram of the scene's beam for the SLM's panel, made by
  :class:`angvel.instrument.validate.run.HologramDesign` — the hologram a validation run shows
  (``angvel.instrument.optics.hologram.petal_hologram``, quantised with the panel's calibration).
- :func:`file_hologram`: an 8-bit PNG (:func:`angvel.instrument.optics.hologram_png.read_hologram_png`,
  e.g. written by ``angvel hologram``); the LUT it was quantised with is read from its text
  chunks (``lut_levels``, ``lut_stroke_rad``; an affine table) when the file has them, else
  the panel's default calibration.
- :func:`show_and_verify`: show it, read the frame back and compare (:func:`verify`): the
  number of pixels that differ, the largest gray-level difference and the largest phase
  difference (rad, through the LUT in use, wrapped to ±π). A Qt SLM is read back from its
  screen; a simulated SLM has no screen, so its driver's copy of the frame is compared.

These run in the device thread (:mod:`angvel.gui.device_worker`): designing a hologram takes a
few hundred ms, and a simulated SLM propagates the beam when a frame is shown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from angvel.instrument.errors import AngvelError
from angvel.instrument.optics.lut import PhaseLUT

#: How a read-back was made, by the SLM's kind.
READ_SCREEN = "read back from the SLM's screen"
READ_DRIVER = "the driver's copy of the frame: a simulated SLM has no screen to read back"


class SlmPanelError(AngvelError):
    """The SLM panel cannot do what was asked (no SLM connected, nothing to show)."""


@dataclass(frozen=True, eq=False)
class PanelHologram:
    """A hologram the panel can show: ``gray`` ((rows, cols) levels, read-only), the ``lut`` it
    was quantised with, where it came from (``source``) and where the LUT came from
    (``lut_source``); ``hologram`` the designed
    :class:`~angvel.instrument.optics.hologram.Hologram` (None for a file)."""

    gray: np.ndarray
    lut: PhaseLUT
    source: str
    lut_source: str
    hologram: Any = None

    @property
    def frame(self) -> Any:
        """What to give the SLM's ``show``: the designed hologram (the driver checks its panel)
        or the gray frame of a file."""
        return self.hologram if self.hologram is not None else self.gray


def lut_text(lut: PhaseLUT) -> str:
    """The LUT in words: levels, phase stroke (in π rad) and the gray level of 2π."""
    return (f"{lut.levels} levels, stroke {lut.stroke / math.pi:.3f}π rad, "
            f"2π at gray level {lut.two_pi_level:.1f}")


def scene_hologram(scene: Any, panel: Any, design: Any = None) -> PanelHologram:
    """The petal hologram of ``scene``'s beam for ``panel`` (an
    :class:`~angvel.instrument.optics.slm_models.SLMModel`), as a validation run shows it;
    ``design`` a :class:`~angvel.instrument.validate.run.HologramDesign` (default: the
    validation's). Raises the design's errors (a scene without an LG beam, a carrier that
    does not separate the orders)."""
    from angvel.instrument.validate.run import HologramDesign

    h = (design or HologramDesign()).make(scene, panel)
    meta = h.metadata
    l, w0 = meta.get("l", "?"), meta.get("w0_um", "?")
    source = (f"scene {scene.name!r}: petal hologram l = ±{str(l).lstrip('-')}, w0 = {w0} µm at the SLM, "
              f"{h.encoding.name} encoding, predicted first-order efficiency {100 * h.predicted_efficiency:.1f} %")
    default = h.lut.phases.shape == panel.default_lut().phases.shape and np.array_equal(h.lut.phases,
                                                                                          panel.default_lut().phases)
    lut_source = f"{panel.name}'s {'default calibration' if default else 'calibration'}"
    return PanelHologram(h.gray, h.lut, source, lut_source, h)


def file_hologram(path: str | Path, panel: Any) -> PanelHologram:
    """The hologram in the 8-bit PNG ``path`` for ``panel``. Raises HologramFormatError for
    a PNG that is not the panel's size (or not 8-bit gray), OSError if it cannot be read."""
    from angvel.instrument.optics.errors import HologramFormatError
    from angvel.instrument.optics.hologram_png import read_hologram_png

    p = Path(path)
    gray, text = read_hologram_png(p)
    if gray.shape != panel.shape:
        raise HologramFormatError(
            f"{p.name} is {gray.shape[1]}×{gray.shape[0]} px, the {panel.name} panel "
            f"{panel.width}×{panel.height} px"
        )
    lut, lut_source = _file_lut(text, panel)
    made = text.get("slm")
    source = f"file {p.name}" + (f" (made for {made}" + (f", l = {text['l']}" if "l" in text else "") + ")"
                                 if made else "")
    gray.setflags(write=False)
    return PanelHologram(gray, lut, source, lut_source)


def _file_lut(text: dict[str, str], panel: Any) -> tuple[PhaseLUT, str]:
    """The LUT a PNG's text chunks name (an affine table of that stroke), or the panel's."""
    default = panel.default_lut()
    try:
        levels = int(text["lut_levels"])
        stroke = float(text["lut_stroke_rad"])
    except (KeyError, ValueError):
        return default, f"{panel.name}'s default calibration (the file names no LUT)"
    if levels == default.levels and math.isclose(stroke, default.stroke, rel_tol=1e-9):
        return default, f"{panel.name}'s default calibration (as the file says)"
    bits = int(round(math.log2(levels))) if levels > 1 else 0
    if 2**bits != levels or not math.isfinite(stroke) or stroke <= 0:
        return default, f"{panel.name}'s default calibration (the file's LUT, {levels} levels, is not usable)"
    return PhaseLUT.linear(stroke, bits), "the file's (affine, from its text chunks)"


@dataclass(frozen=True)
class Verification:
    """A read-back compared with the frame meant to be shown: ``differing`` of ``total``
    pixels, the largest gray-level difference, the largest phase difference (rad, wrapped to
    ±π, through the LUT), the first differing pixel (row, col) or None, how it was read
    (``read_from``) and ``note`` (the driver's own complaint, if it made one)."""

    differing: int
    total: int
    max_level_diff: int
    max_phase_diff_rad: float
    first: tuple[int, int] | None
    read_from: str
    note: str = ""

    @property
    def match(self) -> bool:
        """True when every pixel reads back as meant."""
        return self.differing == 0

    def text(self) -> str:
        """One line: match, or mismatch with how much."""
        head = (f"match: all {self.total} pixels as meant" if self.match else
                f"MISMATCH: {self.differing} of {self.total} pixels differ (first at row, col {self.first}); "
                f"largest difference {self.max_level_diff} gray levels")
        return f"{head}; max phase difference {self.max_phase_diff_rad:.4f} rad ({self.read_from})"


def verify(intended: np.ndarray, shown: np.ndarray, lut: PhaseLUT, read_from: str, note: str = "") -> Verification:
    """Compare the gray frame read back (``shown``) with ``intended`` through ``lut`` (see
    :class:`Verification`). A read-back of another size differs everywhere (phase difference
    π, the most a phase can differ)."""
    want = np.asarray(intended)
    got = np.asarray(shown)
    total = int(want.size)
    if got.shape != want.shape:
        note = (note + "; " if note else "") + f"read back {got.shape} instead of {want.shape}"
        return Verification(total, total, int(lut.levels - 1), math.pi, (0, 0), read_from, note)
    diff = want != got
    n = int(np.count_nonzero(diff))
    if n == 0:
        return Verification(0, total, 0, 0.0, None, read_from, note)
    first = tuple(int(v) for v in np.argwhere(diff)[0])
    levels = int(np.max(np.abs(want.astype(np.int64) - got.astype(np.int64))))
    g = np.clip(got.astype(np.int64), 0, lut.levels - 1)
    d = lut.phase(g) - lut.phase(want.astype(np.int64))
    wrapped = np.abs(np.mod(d + math.pi, 2 * math.pi) - math.pi)
    return Verification(n, total, levels, float(wrapped.max()), (first[0], first[1]), read_from, note)


def read_back(slm: Any) -> tuple[np.ndarray, str]:
    """(gray frame, how it was read) of what ``slm`` shows: its screen when the driver can read
    it back (``read_back()``: a Qt SLM), else the driver's copy. Raises SlmPanelError when
    nothing is shown."""
    if hasattr(slm, "read_back"):
        return np.asarray(slm.read_back()), READ_SCREEN
    frame = slm.frame
    if frame is None:
        raise SlmPanelError("the SLM shows no hologram yet")
    return np.asarray(frame), READ_DRIVER


def show_and_verify(slm: Any, hologram: PanelHologram) -> Verification:
    """Show ``hologram`` on the open ``slm``, read it back and compare. A driver that checks
    its own read-back and refuses (DisplayVerificationError) still has its screen read and
    compared, with its message as the note; other errors are raised."""
    note = ""
    try:
        slm.show(hologram.frame)
    except AngvelError as exc:
        from angvel.drivers.display.errors import DisplayVerificationError

        if not isinstance(exc, DisplayVerificationError):
            raise
        note = str(exc)
    shown, where = read_back(slm)
    return verify(hologram.gray, shown, hologram.lut, where, note)
