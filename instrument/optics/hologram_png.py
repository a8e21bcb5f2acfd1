"""8-bit grayscale PNG files of holograms, written with numpy + zlib + struct only.

Format (PNG specification, ISO/IEC 15948): signature, IHDR (width, height, bit depth 8,
colour type 0 = grayscale, no interlace), optional tEXt chunks (keyword, NUL, Latin-1 text),
one IDAT (zlib stream of rows, each prefixed by filter type 0), IEND; every chunk carries a
CRC-32 of its type and data. Row 0 of the array is the top row of the image, i.e. the top
row of the SLM panel.
"""

from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path
from typing import Mapping

import numpy as np

from angvel.instrument.optics.errors import HologramFormatError, SlmParameterError
from angvel.instrument.optics.hologram import Hologram

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _chunk(kind: bytes, data: bytes) -> bytes:
    crc = zlib.crc32(kind + data) & 0xFFFFFFFF
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)


def _text_chunk(keyword: str, text: str) -> bytes:
    try:
        key = keyword.encode("latin-1")
        value = text.encode("latin-1")
    except UnicodeEncodeError:
        raise SlmParameterError(f"PNG text {keyword!r}: {text!r} is not Latin-1") from None
    if not 1 <= len(key) <= 79 or b"\x00" in key or b"\x00" in value:
        raise SlmParameterError(f"PNG text keyword {keyword!r} must be 1-79 characters without NUL")
    return _chunk(b"tEXt", key + b"\x00" + value)


def encode_png_gray8(image: np.ndarray, text: Mapping[str, str] | None = None) -> bytes:
    """The PNG file bytes of a 2-D uint8 image ([row, col], row 0 at the top) with optional
    tEXt chunks. Raises HologramFormatError for a non-2-D or non-uint8 array."""
    img = np.asarray(image)
    if img.ndim != 2 or img.dtype != np.uint8 or min(img.shape) < 1:
        raise HologramFormatError(
            f"an 8-bit grayscale PNG needs a 2-D uint8 array, got shape {img.shape} dtype {img.dtype}"
        )
    height, width = img.shape
    rows = np.empty((height, width + 1), dtype=np.uint8)
    rows[:, 0] = 0  # filter type 0 (None) for every row
    rows[:, 1:] = img
    parts = [PNG_SIGNATURE, _chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))]
    for key, value in (text or {}).items():
        parts.append(_text_chunk(str(key), str(value)))
    parts.append(_chunk(b"IDAT", zlib.compress(rows.tobytes(), 6)))
    parts.append(_chunk(b"IEND", b""))
    return b"".join(parts)


def decode_png_gray8(data: bytes) -> tuple[np.ndarray, dict[str, str]]:
    """(image, text) of an 8-bit grayscale, non-interlaced PNG whose rows use filter type 0
    (what :func:`encode_png_gray8` writes). CRCs are verified.

    Raises HologramFormatError for anything else (bad signature or CRC, other colour types,
    bit depths, interlacing or filters).
    """
    if data[:8] != PNG_SIGNATURE:
        raise HologramFormatError("not a PNG file (bad signature)")
    pos = 8
    header: tuple[int, ...] | None = None
    idat = bytearray()
    text: dict[str, str] = {}
    while pos < len(data):
        if pos + 8 > len(data):
            raise HologramFormatError("truncated PNG chunk header")
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length : pos + 12 + length])
        if zlib.crc32(kind + body) & 0xFFFFFFFF != crc:
            raise HologramFormatError(f"PNG chunk {kind!r} has a bad CRC")
        pos += 12 + length
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        elif kind == b"tEXt":
            key, _, value = body.partition(b"\x00")
            text[key.decode("latin-1")] = value.decode("latin-1")
        elif kind == b"IEND":
            break
    if header is None:
        raise HologramFormatError("PNG has no IHDR chunk")
    width, height, depth, colour, _, _, interlace = header
    if depth != 8 or colour != 0 or interlace != 0:
        raise HologramFormatError(
            f"only 8-bit grayscale non-interlaced PNGs are read, got depth {depth}, colour type "
            f"{colour}, interlace {interlace}"
        )
    raw = np.frombuffer(zlib.decompress(bytes(idat)), dtype=np.uint8)
    if raw.size != height * (width + 1):
        raise HologramFormatError(f"PNG image data has {raw.size} bytes, expected {height * (width + 1)}")
    rows = raw.reshape(height, width + 1)
    if np.any(rows[:, 0] != 0):
        raise HologramFormatError("PNG rows use filters other than type 0; not supported here")
    return rows[:, 1:].copy(), text


def write_hologram_png(
    hologram: Hologram | np.ndarray, path: str | os.PathLike, text: Mapping[str, str] | None = None
) -> Path:
    """Write a hologram's gray levels (or a 2-D uint8 frame) as an 8-bit grayscale PNG.

    The PNG is exactly the panel's resolution (one image pixel per SLM pixel); a Hologram's
    description (model, encoding, carrier, LUT, l, w0, …) goes into tEXt chunks, plus ``text``.
    Returns the path written. Raises HologramFormatError for frames that are not 2-D uint8
    (e.g. a >8-bit panel), OSError if the file cannot be written.
    """
    entries: dict[str, str] = {"Software": "angvel angvel.drivers.slm"}
    if isinstance(hologram, Hologram):
        gray = hologram.gray
        entries.update({k: str(v) for k, v in hologram.describe().items()})
    else:
        gray = np.asarray(hologram)
    entries.update({str(k): str(v) for k, v in (text or {}).items()})
    out = Path(path)
    out.write_bytes(encode_png_gray8(gray, entries))
    return out


def read_hologram_png(path: str | os.PathLike) -> tuple[np.ndarray, dict[str, str]]:
    """(gray, text) of a PNG written by :func:`write_hologram_png`."""
    return decode_png_gray8(Path(path).read_bytes())
