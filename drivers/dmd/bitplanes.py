"""Packing 24 binary frames into the bit planes of one 24-bit video frame, and back.

In pattern mode the DLPC350 splits each 24-bit frame arriving on its video port into 24
bit planes and shows them as 1-bit patterns. A 1-bit pattern number k addresses plane k in
the device's order: 0–7 = green bits 0–7, 8–15 = red bits 0–7, 16–23 = blue bits 0–7
(TI: the video port's colour order is green, red, blue). A frame here is an (H, W, 3)
uint8 array with channels R, G, B, as a display shows it; binary frame k of a group of 24
goes into plane k, so a LUT with pattern numbers 0…23 in order plays the frames in order.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from angvel.drivers.dmd.errors import DmdParameterError

#: Bit planes per 24-bit frame.
PLANES_PER_FRAME = 24
_RED, _GREEN, _BLUE = 0, 1, 2
#: For each plane (1-bit pattern number) 0–23: (channel index in an RGB array, bit).
PLANE_ORDER: tuple[tuple[int, int], ...] = tuple(
    (channel, bit) for channel in (_GREEN, _RED, _BLUE) for bit in range(8)
)


def pack_bit_planes(planes: np.ndarray) -> np.ndarray:
    """One 24-bit frame from up to 24 binary images.

    planes: (n, H, W) bool (or 0/1 integers), n ≤ 24; image k goes to plane k, planes n…23
    are dark. Returns (H, W, 3) uint8, channels R, G, B. Raises DmdParameterError for a wrong
    shape, more than 24 images, or values other than 0/1.
    """
    p = np.asarray(planes)
    if p.ndim != 3 or not 1 <= p.shape[0] <= PLANES_PER_FRAME:
        raise DmdParameterError(
            f"planes must have shape (n, H, W) with 1 <= n <= {PLANES_PER_FRAME}, got {p.shape}"
        )
    if p.dtype != bool:
        if not np.issubdtype(p.dtype, np.integer) or np.any((p != 0) & (p != 1)):
            raise DmdParameterError("binary planes must be bool or contain only 0 and 1")
        p = p.astype(bool)
    frame = np.zeros(p.shape[1:] + (3,), dtype=np.uint8)
    for k in range(p.shape[0]):
        channel, bit = PLANE_ORDER[k]
        frame[:, :, channel] |= p[k].astype(np.uint8) << np.uint8(bit)
    return frame


def unpack_bit_planes(frame: np.ndarray, count: int = PLANES_PER_FRAME) -> np.ndarray:
    """The first ``count`` (1–24) binary images of a 24-bit frame.

    frame: (H, W, 3) uint8, channels R, G, B. Returns (count, H, W) bool. Raises
    DmdParameterError for a wrong shape or dtype or a count outside 1–24.
    """
    f = np.asarray(frame)
    if f.ndim != 3 or f.shape[2] != 3 or f.dtype != np.uint8:
        raise DmdParameterError(f"frame must be (H, W, 3) uint8, got {f.shape} {f.dtype}")
    if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= PLANES_PER_FRAME:
        raise DmdParameterError(f"count must be an integer 1..{PLANES_PER_FRAME}, got {count!r}")
    out = np.empty((count,) + f.shape[:2], dtype=bool)
    for k in range(count):
        channel, bit = PLANE_ORDER[k]
        out[k] = (f[:, :, channel] >> np.uint8(bit)) & np.uint8(1) == 1
    return out


def set_plane_region(frame: np.ndarray, plane: int, row0: int, col0: int, mask: np.ndarray) -> None:
    """Turn on, in place, the pixels of ``mask`` (a bool array placed with its [0, 0] at
    (row0, col0)) in bit plane ``plane`` (0–23) of an (H, W, 3) uint8 ``frame``. Used to
    draw a small disc without building a full-size binary image."""
    set_planes_region(frame, (plane,), row0, col0, mask)


def set_planes_region(
    frame: np.ndarray, planes: Iterable[int], row0: int, col0: int, mask: np.ndarray
) -> None:
    """:func:`set_plane_region` for several bit planes at once: the pixels of ``mask`` are
    turned on in every plane of ``planes`` (each 0–23) with one pass over the region, where
    a hold-mode frame (the same disc in all 24 planes) would otherwise take 24."""
    bits = np.zeros(3, dtype=np.uint8)  # per channel R, G, B: the bits to turn on
    for plane in planes:
        if not 0 <= plane < PLANES_PER_FRAME:
            raise DmdParameterError(f"plane must be 0..{PLANES_PER_FRAME - 1}, got {plane!r}")
        channel, bit = PLANE_ORDER[plane]
        bits[channel] |= np.uint8(1 << bit)
    h, w = mask.shape
    view = frame[row0 : row0 + h, col0 : col0 + w, :]
    # 0/1 times the bits: the channel's bits where the mask is on, 0 elsewhere (no overflow)
    view |= mask.astype(np.uint8)[:, :, None] * bits
