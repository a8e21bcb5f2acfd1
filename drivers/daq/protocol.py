"""The angvel DAQ wire protocol, version 1: pure bytes ↔ frames, no I/O (docs/daq-protocol.md).

Host → device: ASCII command lines ending in LF (``RATE 100000\\n``).
Device → host: binary frames only — DATA frames with samples and REPLY frames carrying the
answer to a command as ASCII text (``OK RATE 100000`` / ``ERR RATE <reason>``).

Frame layout, little-endian, 28-byte header + payload + 4-byte CRC::

    off size field
     0   4   sync         A5 5A C3 3C
     4   1   version      1
     5   1   kind         1 = DATA, 2 = REPLY
     6   1   format       DATA: 1 = I16 (signed ADC codes), 2 = F32 (volts); REPLY: 0
     7   1   channel      DATA: analog input number; REPLY: 0
     8   2   count        DATA: samples (1..4096); REPLY: text bytes (0..1024)
    10   2   flags        0 (reserved)
    12   8   first_index  DATA: device sample counter of the first sample (0 at START); REPLY: 0
    20   4   scale        DATA: volts per code for I16 (float32), 1.0 for F32; REPLY: 0.0
    24   4   header_crc   CRC-32 of bytes 0..23
    28   N   payload      DATA: count samples (I16: 2 bytes each, F32: 4 bytes each); REPLY: text
  28+N   4   frame_crc    CRC-32 of bytes 0..27+N

CRC-32 is ``zlib.crc32``: the IEEE 802.3 / ISO-HDLC CRC (polynomial 0x04C11DB7, reflected
0xEDB88320, initial value and final XOR 0xFFFFFFFF; CRC of b"123456789" is 0xCBF43926).

:class:`FrameParser` is incremental: feed it any chunks of bytes; it returns the complete,
valid frames and skips everything else, counting skipped bytes and failed CRCs. After a
failed check it resumes the search one byte after the rejected sync word, so a corrupted
frame never takes a good frame down with it.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from angvel.drivers.daq.base import DaqConstraints, DaqIdentity
from angvel.drivers.daq.errors import DaqCommandError, DaqIdentityError, DaqProtocolError

SYNC = b"\xa5\x5a\xc3\x3c"
VERSION = 1
HEADER = struct.Struct("<4sBBBBHHQf")  # up to and excluding header_crc
HEADER_LEN = HEADER.size + 4  # 28, with header_crc
CRC_LEN = 4
MAX_SAMPLES = 4096  # samples in one DATA frame
MAX_REPLY = 1024  # text bytes in one REPLY frame
MAX_COMMAND = 256  # bytes in one command line, LF included
#: Longest frame on the wire (an F32 frame of MAX_SAMPLES samples).
MAX_FRAME_LEN = HEADER_LEN + 4 * MAX_SAMPLES + CRC_LEN
#: Protocol tag a device gives as the first field of its IDN reply.
PROTOCOL_TAG = "AVDAQ/1"
#: Garbage bytes quoted in error messages.
GARBAGE_EXCERPT = 64

assert HEADER.size == 24


class FrameKind(IntEnum):
    """Frame kinds (byte 5)."""

    DATA = 1
    REPLY = 2


class SampleFormat(IntEnum):
    """Sample formats of DATA frames (byte 6): I16 = signed 16-bit ADC codes (volts = code ×
    scale), F32 = IEEE-754 float32 volts."""

    I16 = 1
    F32 = 2

    @property
    def dtype(self) -> np.dtype:
        """The little-endian numpy dtype of one sample on the wire."""
        return np.dtype("<i2") if self is SampleFormat.I16 else np.dtype("<f4")


def crc32(data: bytes | bytearray | memoryview) -> int:
    """CRC-32/ISO-HDLC of ``data`` (zlib.crc32), as an unsigned 32-bit int."""
    return zlib.crc32(data) & 0xFFFFFFFF


@dataclass(frozen=True)
class DataFrame:
    """A DATA frame: ``values`` as sent (int16 codes or float32 volts), first sample's device
    counter ``first_index``, ``scale`` in V per code (I16) or 1.0 (F32)."""

    first_index: int
    channel: int
    sample_format: SampleFormat
    scale: float
    values: np.ndarray

    def volts(self) -> np.ndarray:
        """Samples in volts, float64: exact widening for F32, ``code × scale`` for I16."""
        if self.sample_format is SampleFormat.F32:
            return self.values.astype(np.float64)
        return self.values.astype(np.float64) * np.float64(self.scale)


@dataclass(frozen=True)
class ReplyFrame:
    """A REPLY frame: the device's answer to one command, as text."""

    text: str


Frame = DataFrame | ReplyFrame


def _pack(
    kind: FrameKind, fmt: int, channel: int, count: int, first_index: int, scale: float, payload: bytes
) -> bytes:
    head = HEADER.pack(SYNC, VERSION, kind, fmt, channel, count, 0, first_index, scale)
    head += struct.pack("<I", crc32(head))
    body = head + payload
    return body + struct.pack("<I", crc32(body))


def encode_data_frame(
    first_index: int, values: np.ndarray, sample_format: SampleFormat, channel: int = 0, scale: float = 1.0
) -> bytes:
    """One DATA frame. ``values`` are int16 codes (I16) or volts (F32, rounded to float32).

    Raises DaqProtocolError for an empty or too long block, a negative index or a channel > 255.
    """
    n = int(values.size)
    if not 1 <= n <= MAX_SAMPLES:
        raise DaqProtocolError(f"a DATA frame holds 1..{MAX_SAMPLES} samples, got {n}")
    if not 0 <= first_index < 2**64:
        raise DaqProtocolError(f"first_index must fit an unsigned 64-bit counter, got {first_index}")
    if not 0 <= channel <= 255:
        raise DaqProtocolError(f"channel must be 0..255, got {channel}")
    if sample_format is SampleFormat.I16 and values.dtype.kind not in "iu":
        raise DaqProtocolError(f"I16 frames carry integer ADC codes, got dtype {values.dtype}")
    payload = np.ascontiguousarray(values, dtype=sample_format.dtype).tobytes()
    if sample_format is SampleFormat.F32:
        scale = 1.0
    return _pack(FrameKind.DATA, sample_format, channel, n, first_index, scale, payload)


def encode_reply_frame(text: str) -> bytes:
    """One REPLY frame carrying ``text`` (ASCII, at most :data:`MAX_REPLY` bytes)."""
    payload = text.encode("ascii")
    if len(payload) > MAX_REPLY:
        raise DaqProtocolError(f"a REPLY holds at most {MAX_REPLY} bytes, got {len(payload)}")
    return _pack(FrameKind.REPLY, 0, 0, len(payload), 0, 0.0, payload)


def volts_to_codes(volts: np.ndarray, range_v: float) -> tuple[np.ndarray, float]:
    """A 16-bit ADC over ±``range_v``: codes = round(V / scale) clipped to int16, with
    scale = range_v / 32768 (V per code, rounded to float32). Returns (codes, scale)."""
    scale = float(np.float32(range_v / 32768.0))
    codes = np.clip(np.rint(volts / scale), -32768, 32767).astype(np.int16)
    return codes, scale


@dataclass
class ParserStats:
    """What an incremental parser has seen: valid frames, bytes skipped as garbage, and header
    or frame CRC failures."""

    frames: int = 0
    garbage_bytes: int = 0
    header_errors: int = 0
    crc_errors: int = 0


class FrameParser:
    """Incremental parser: ``feed(chunk)`` returns the complete valid frames in order.

    Holds at most one frame's worth of unparsed bytes (plus the chunk being fed), so the
    memory it uses is bounded by :data:`MAX_FRAME_LEN` and the caller's chunk size.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.stats = ParserStats()
        self._garbage = bytearray()

    @property
    def garbage_excerpt(self) -> bytes:
        """The first :data:`GARBAGE_EXCERPT` garbage bytes since :meth:`clear_garbage_excerpt`."""
        return bytes(self._garbage)

    def clear_garbage_excerpt(self) -> None:
        """Forget the garbage excerpt (the counters stay)."""
        self._garbage.clear()

    @property
    def buffered(self) -> int:
        """Bytes held waiting for the rest of a frame."""
        return len(self._buf)

    def reset(self) -> None:
        """Drop buffered bytes (e.g. after reopening the link)."""
        self._buf.clear()
        self._garbage.clear()

    def _skip(self, buf: bytearray, start: int, stop: int) -> None:
        if stop > start:
            self.stats.garbage_bytes += stop - start
            room = GARBAGE_EXCERPT - len(self._garbage)
            if room > 0:
                self._garbage += buf[start : min(stop, start + room)]

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        """Add bytes and return every frame completed by them (possibly none)."""
        buf = self._buf
        buf += data
        frames: list[Frame] = []
        pos = 0
        n = len(buf)
        while True:
            i = buf.find(SYNC, pos)
            if i < 0:
                keep = _partial_sync_suffix(buf, pos)
                self._skip(buf, pos, n - keep)
                pos = n - keep
                break
            self._skip(buf, pos, i)
            pos = i
            if n - i < HEADER_LEN:
                break
            frame_or_len = self._header(buf, i)
            if frame_or_len is None:
                self.stats.header_errors += 1
                self._skip(buf, i, i + 1)
                pos = i + 1
                continue
            total = frame_or_len
            if n - i < total:
                break
            (crc,) = struct.unpack_from("<I", buf, i + total - CRC_LEN)
            with memoryview(buf) as view:
                ok = crc32(view[i : i + total - CRC_LEN]) == crc
            if not ok:
                self.stats.crc_errors += 1
                self._skip(buf, i, i + 1)
                pos = i + 1
                continue
            frames.append(self._decode(buf, i))
            self.stats.frames += 1
            pos = i + total
        del buf[:pos]
        return frames

    @staticmethod
    def _header(buf: bytearray, i: int) -> int | None:
        """Total frame length if the header at ``i`` is valid, else None."""
        (hcrc,) = struct.unpack_from("<I", buf, i + HEADER.size)
        with memoryview(buf) as view:
            if crc32(view[i : i + HEADER.size]) != hcrc:
                return None
        _, version, kind, fmt, channel, count, _flags, _first, _scale = HEADER.unpack_from(buf, i)
        if version != VERSION:
            return None
        if kind == FrameKind.DATA:
            if fmt not in (SampleFormat.I16, SampleFormat.F32) or not 1 <= count <= MAX_SAMPLES:
                return None
            return HEADER_LEN + count * SampleFormat(fmt).dtype.itemsize + CRC_LEN
        if kind == FrameKind.REPLY:
            if count > MAX_REPLY:
                return None
            return HEADER_LEN + count + CRC_LEN
        return None

    @staticmethod
    def _decode(buf: bytearray, i: int) -> Frame:
        _, _, kind, fmt, channel, count, _flags, first, scale = HEADER.unpack_from(buf, i)
        start = i + HEADER_LEN
        if kind == FrameKind.REPLY:
            text = bytes(buf[start : start + count]).decode("ascii", errors="replace")
            return ReplyFrame(text)
        sf = SampleFormat(fmt)
        values = np.frombuffer(bytes(buf[start : start + count * sf.dtype.itemsize]), dtype=sf.dtype)
        return DataFrame(first, channel, sf, float(scale), values)


def _partial_sync_suffix(buf: bytearray, pos: int) -> int:
    """Length of the longest tail of ``buf[pos:]`` that is a proper prefix of SYNC."""
    for k in range(min(len(SYNC) - 1, len(buf) - pos), 0, -1):
        if buf[len(buf) - k :] == SYNC[:k]:
            return k
    return 0


# -- command and reply text -----------------------------------------------------------------


def command_line(text: str) -> bytes:
    """The bytes of one command: ASCII text plus LF. Raises DaqProtocolError if too long or
    not ASCII or containing a line break."""
    if "\n" in text or "\r" in text:
        raise DaqProtocolError(f"a command is one line, got {text!r}")
    try:
        line = text.encode("ascii") + b"\n"
    except UnicodeEncodeError:
        raise DaqProtocolError(f"commands are ASCII, got {text!r}") from None
    if len(line) > MAX_COMMAND:
        raise DaqProtocolError(f"a command line is at most {MAX_COMMAND} bytes, got {len(line)}")
    return line


def command_word(text: str) -> str:
    """The word a reply to command ``text`` carries: its first word without a trailing "?"
    (``"RATE 1000"`` → ``"RATE"``, ``"IDN?"`` → ``"IDN"``)."""
    return text.split(" ", 1)[0].rstrip("?")


def parse_reply(command: str, text: str, where: str) -> str | None:
    """The argument text of an ``OK <word> ...`` reply to ``command``; None if the reply belongs
    to another command (a stale answer). Raises DaqCommandError on ``ERR <word> <reason>`` and
    DaqProtocolError on anything else."""
    word = command_word(command)
    status, _, rest = text.partition(" ")
    rword, _, arg = rest.partition(" ")
    if status not in ("OK", "ERR"):
        raise DaqProtocolError(f"{where}: reply {text!r} to {command!r} is neither OK nor ERR")
    if rword != word:
        return None
    if status == "ERR":
        raise DaqCommandError(f"{where}: device refused {command!r}: {arg}", command=command, reason=arg)
    return arg


def format_identity(vendor: str, model: str, serial_number: str, firmware: str) -> str:
    """The argument of an IDN reply: ``AVDAQ/1,<vendor>,<model>,<serial>,<firmware>``."""
    fields = (vendor, model, serial_number, firmware)
    for f in fields:
        if "," in f or not f.isascii():
            raise DaqProtocolError(f"identity fields are ASCII without commas, got {f!r}")
    return ",".join((PROTOCOL_TAG, *fields))


def parse_identity(arg: str, port: str) -> DaqIdentity:
    """A :class:`DaqIdentity` from the argument of an IDN reply. Raises DaqIdentityError
    quoting the reply if it is not ``AVDAQ/1,vendor,model,serial,firmware``."""
    fields = arg.split(",")
    if len(fields) != 5 or fields[0] != PROTOCOL_TAG or not all(fields[1:]):
        raise DaqIdentityError(
            f"{port}: the device identifies as {arg!r}, expected "
            f"'{PROTOCOL_TAG},<vendor>,<model>,<serial>,<firmware>' (docs/daq-protocol.md)"
        )
    return DaqIdentity(
        vendor=fields[1], model=fields[2], serial_number=fields[3], firmware=fields[4], port=port
    )


@dataclass(frozen=True)
class Capabilities:
    """A device's answer to ``CAP?``: the generic :class:`DaqConstraints` plus the sample
    formats it can send and its largest DATA frame (samples)."""

    constraints: DaqConstraints
    formats: tuple[SampleFormat, ...]
    max_count: int


def format_capabilities(caps: Capabilities) -> str:
    """The argument of a CAP reply, ``key=value`` pairs separated by spaces."""
    c = caps.constraints
    return " ".join(
        (
            f"rate_min={c.min_rate_hz!r}",
            f"rate_max={c.max_rate_hz!r}",
            "ranges=" + ",".join(repr(float(r)) for r in c.ranges_v),
            "channels=" + ",".join(str(ch) for ch in c.channels),
            "formats=" + ",".join(f.name for f in caps.formats),
            f"max_count={caps.max_count}",
        )
    )


def parse_capabilities(arg: str, port: str) -> Capabilities:
    """:class:`Capabilities` from the argument of a CAP reply. Raises DaqProtocolError naming
    the field that is missing or malformed."""
    pairs: dict[str, str] = {}
    for item in arg.split():
        key, sep, value = item.partition("=")
        if not sep:
            raise DaqProtocolError(f"{port}: CAP reply item {item!r} is not key=value")
        pairs[key] = value
    try:
        min_rate = float(pairs["rate_min"])
        max_rate = float(pairs["rate_max"])
        ranges = tuple(float(r) for r in pairs["ranges"].split(","))
        channels = tuple(int(ch) for ch in pairs["channels"].split(","))
        formats = tuple(SampleFormat[f] for f in pairs["formats"].split(","))
        max_count = int(pairs["max_count"])
    except KeyError as exc:
        raise DaqProtocolError(f"{port}: CAP reply {arg!r} lacks or misnames {exc}") from None
    except ValueError as exc:
        raise DaqProtocolError(f"{port}: CAP reply {arg!r} has a malformed value: {exc}") from None
    values = (min_rate, max_rate, *ranges)
    if not all(math.isfinite(v) and v > 0 for v in values) or min_rate > max_rate:
        raise DaqProtocolError(f"{port}: CAP reply {arg!r} has impossible rates or ranges")
    if not 1 <= max_count <= MAX_SAMPLES or not channels or not formats:
        raise DaqProtocolError(f"{port}: CAP reply {arg!r} has no channels/formats or a bad max_count")
    return Capabilities(DaqConstraints(min_rate, max_rate, ranges, channels), formats, max_count)
