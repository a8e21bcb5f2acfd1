"""Frames a pixel-exact display shows, and the bit-for-bit comparison of what came back.

Two kinds of frame, both ``uint8`` and indexed ``[row, col]`` with row 0 at the top of the
screen:

* an 8-bit gray frame, shape (H, W) — an SLM hologram (gray level g is sent as R = G = B = g);
* a 24-bit frame, shape (H, W, 3), channels R, G, B — a DMD video-port frame whose 24 bit
  planes each carry a binary mirror image (``angvel.drivers.dmd.bitplanes``).

No Qt here: the toolkit-specific code is in :mod:`angvel.drivers.display.qt`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from angvel.drivers.display.errors import DisplayFrameError


def as_display_frame(frame: np.ndarray) -> np.ndarray:
    """The frame as a C-contiguous uint8 array of shape (H, W) or (H, W, 3).

    Raises DisplayFrameError naming the shape and dtype for anything else (other dtypes are
    refused, never rescaled: a display that stretched levels would not be pixel exact).
    """
    a = np.asarray(frame)
    if a.dtype != np.uint8:
        raise DisplayFrameError(f"a display frame must be uint8, got dtype {a.dtype}")
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 3)) or min(a.shape[:2]) < 1:
        raise DisplayFrameError(
            f"a display frame must be (H, W) gray or (H, W, 3) RGB, got shape {a.shape}"
        )
    return np.ascontiguousarray(a)


def frame_size(frame: np.ndarray) -> tuple[int, int]:
    """(width, height) of a frame in pixels."""
    return int(frame.shape[1]), int(frame.shape[0])


def as_rgb(frame: np.ndarray) -> np.ndarray:
    """The (H, W, 3) RGB frame a screen shows for ``frame`` (gray g → (g, g, g))."""
    f = as_display_frame(frame)
    return np.repeat(f[:, :, None], 3, axis=2) if f.ndim == 2 else f


@dataclass(frozen=True)
class FrameMismatch:
    """How a read-back differs from the intended frame: number of differing pixels, the
    first one in row-major order (row, col) and its intended and shown RGB values; or a
    size difference (then ``pixels`` is the intended pixel count)."""

    pixels: int
    first: tuple[int, int] | None
    expected: tuple[int, ...] | None
    shown: tuple[int, ...] | None
    shown_size: tuple[int, int] | None = None

    def __str__(self) -> str:
        if self.shown_size is not None:
            return f"read back {self.shown_size[0]}x{self.shown_size[1]} px instead of the frame's size"
        return (
            f"{self.pixels} pixel(s) differ; first at (row, col) = {self.first}: "
            f"intended RGB {self.expected}, shown {self.shown}"
        )


def compare_frames(intended: np.ndarray, shown_rgb: np.ndarray) -> FrameMismatch | None:
    """None if the RGB read-back ``shown_rgb`` (H, W, 3) equals ``intended`` bit for bit,
    else a :class:`FrameMismatch`."""
    want = as_rgb(intended)
    got = np.asarray(shown_rgb)
    if got.shape != want.shape:
        h, w = got.shape[:2] if got.ndim >= 2 else (0, 0)
        return FrameMismatch(want.shape[0] * want.shape[1], None, None, None, (w, h))
    diff = np.any(want != got, axis=2)
    n = int(np.count_nonzero(diff))
    if n == 0:
        return None
    r, c = (int(v) for v in np.unravel_index(int(np.argmax(diff)), diff.shape))
    return FrameMismatch(
        n, (r, c), tuple(int(v) for v in want[r, c]), tuple(int(v) for v in got[r, c])
    )
