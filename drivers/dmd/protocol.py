"""The DLPC350 USB wire format: 64-byte HID reports, messages and replies.

A *message* (host → device) is a 4-byte header — flags, sequence, length (LE u16) — and a
*body*: the opcode as a little-endian u16 (CMD3 then CMD2) followed by the payload. The
length field counts the body bytes (2 + payload). The first report carries the header and
the first 60 body bytes; longer bodies (≤ 512 bytes) continue in header-less 64-byte
reports, zero padded. A *reply* (device → host) has the same header, with the data (no
opcode) starting at byte 4 and the length field counting the data bytes; long replies are
split the same way. Multi-byte fields are little-endian everywhere.

Flag byte: bit 7 read (1) / write (0); bit 6 the host wants a reply; bit 5 NACK, set by the
device; bits 2:0 destination (0 projector control, 1 RFC, 7 debug).

This module knows nothing about individual commands (see :mod:`angvel.drivers.dmd.commands`) and
does no I/O; it is used by the driver and by the emulator alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

from angvel.drivers.dmd.errors import DmdParameterError, DmdProtocolError

#: Size of one HID report without report ID, bytes.
REPORT_SIZE = 64
#: Header bytes at the start of the first report of a message or reply.
HEADER_SIZE = 4
#: Body (message) or data (reply) bytes carried by the first report.
FIRST_REPORT_CAPACITY = REPORT_SIZE - HEADER_SIZE
#: Largest message body (opcode + payload) or reply data, bytes (TI HID_MESSAGE_MAX_SIZE).
MAX_BODY_SIZE = 512
#: Payload bytes of a message that fit in its first report (60 − 2 opcode bytes).
FIRST_REPORT_PAYLOAD = FIRST_REPORT_CAPACITY - 2

_READ_BIT = 0x80
_REPLY_BIT = 0x40
_NACK_BIT = 0x20
_DEST_MASK = 0x07


class Destination(IntEnum):
    """Flag bits 2:0: which part of the controller a message is for."""

    PROJECTOR = 0
    RFC = 1
    DEBUG = 7


@dataclass(frozen=True)
class Flags:
    """The flag byte of a report header.

    read: True for a read, False for a write; reply: the host wants a reply; nack: the
    device reports an error (only in replies); destination: bits 2:0 (0–7).
    """

    read: bool
    reply: bool
    nack: bool = False
    destination: int = Destination.PROJECTOR

    def __post_init__(self) -> None:
        if not 0 <= int(self.destination) <= _DEST_MASK:
            raise DmdParameterError(f"flags destination must be 0..7, got {self.destination!r}")

    def to_byte(self) -> int:
        """The flag byte (0–255)."""
        return (
            (_READ_BIT if self.read else 0)
            | (_REPLY_BIT if self.reply else 0)
            | (_NACK_BIT if self.nack else 0)
            | (int(self.destination) & _DEST_MASK)
        )

    @classmethod
    def from_byte(cls, value: int) -> "Flags":
        """Decode a flag byte; reserved bits 4:3 are ignored."""
        return cls(
            read=bool(value & _READ_BIT),
            reply=bool(value & _REPLY_BIT),
            nack=bool(value & _NACK_BIT),
            destination=value & _DEST_MASK,
        )


def _check_byte(name: str, value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 0xFF:
        raise DmdParameterError(f"{name} must be an integer 0..255, got {value!r}")
    return value


@dataclass(frozen=True)
class Message:
    """One host → device message.

    opcode: 16-bit command number written as 0xCMD2CMD3 (e.g. 0x1A24); payload: bytes after
    the opcode; read: a read (True) or a write (False); reply: ask the device to answer
    (reads always need it; acked writes set it); sequence: 0–255, echoed in the reply;
    destination: flag bits 2:0.
    Raises DmdParameterError for an opcode outside 0..0xFFFF, a bad sequence byte, or a
    body longer than 512 bytes.
    """

    opcode: int
    payload: bytes = b""
    read: bool = False
    reply: bool = True
    sequence: int = 0
    destination: int = Destination.PROJECTOR

    def __post_init__(self) -> None:
        if (
            isinstance(self.opcode, bool)
            or not isinstance(self.opcode, int)
            or not (0 <= self.opcode <= 0xFFFF)
        ):
            raise DmdParameterError(f"opcode must be an integer 0..0xFFFF, got {self.opcode!r}")
        object.__setattr__(self, "payload", bytes(self.payload))
        _check_byte("sequence", self.sequence)
        if len(self.body) > MAX_BODY_SIZE:
            raise DmdParameterError(
                f"message body of {len(self.body)} bytes (opcode 0x{self.opcode:04X}) exceeds "
                f"the DLPC350 maximum of {MAX_BODY_SIZE} bytes"
            )

    @property
    def flags(self) -> Flags:
        """The header flags of this message."""
        return Flags(read=self.read, reply=self.reply, destination=self.destination)

    @property
    def body(self) -> bytes:
        """Opcode (LE u16: CMD3, CMD2) followed by the payload."""
        return self.opcode.to_bytes(2, "little") + self.payload

    def with_sequence(self, sequence: int) -> "Message":
        """A copy with another sequence byte."""
        return Message(self.opcode, self.payload, self.read, self.reply, sequence, self.destination)


@dataclass(frozen=True)
class Reply:
    """One device → host reply.

    flags: the reply's flags (read/reply bits echoed, nack set on error); sequence: echo of
    the message's sequence byte; data: the reply data (empty for a write acknowledgement).
    """

    flags: Flags
    sequence: int
    data: bytes = b""

    def __post_init__(self) -> None:
        object.__setattr__(self, "data", bytes(self.data))
        _check_byte("sequence", self.sequence)
        if len(self.data) > MAX_BODY_SIZE:
            raise DmdParameterError(
                f"reply data of {len(self.data)} bytes exceeds {MAX_BODY_SIZE} bytes"
            )

    @property
    def nack(self) -> bool:
        """True when the device flagged an error."""
        return self.flags.nack


def _split(header: bytes, content: bytes) -> list[bytes]:
    """Header + content split into 64-byte reports: the header and the first 60 content
    bytes, then header-less 64-byte continuations, each zero padded."""
    first = header + content[:FIRST_REPORT_CAPACITY]
    reports = [first.ljust(REPORT_SIZE, b"\x00")]
    rest = content[FIRST_REPORT_CAPACITY:]
    for k in range(0, len(rest), REPORT_SIZE):
        reports.append(rest[k : k + REPORT_SIZE].ljust(REPORT_SIZE, b"\x00"))
    return reports


def _header(flags: Flags, sequence: int, length: int) -> bytes:
    return bytes([flags.to_byte(), sequence]) + length.to_bytes(2, "little")


def encode_message(message: Message) -> list[bytes]:
    """The 64-byte reports (raw, without HID report ID) that carry ``message``."""
    body = message.body
    return _split(_header(message.flags, message.sequence, len(body)), body)


def encode_reply(reply: Reply) -> list[bytes]:
    """The 64-byte reports that carry ``reply`` (data from byte 4, length = data bytes)."""
    return _split(_header(reply.flags, reply.sequence, len(reply.data)), reply.data)


def reports_needed(length: int) -> int:
    """Number of reports for a message body or reply data of ``length`` bytes (≥ 1)."""
    if length <= FIRST_REPORT_CAPACITY:
        return 1
    return 1 + -(-(length - FIRST_REPORT_CAPACITY) // REPORT_SIZE)


def strip_report_id(report: bytes) -> bytes:
    """A raw 64-byte report from a 64-byte pyusb write or a 65-byte hidapi/WebHID write
    whose first byte is report ID 0. Raises DmdProtocolError for any other size."""
    report = bytes(report)
    if len(report) == REPORT_SIZE + 1 and report[0] == 0:
        return report[1:]
    if len(report) != REPORT_SIZE:
        raise DmdProtocolError(
            f"a DLPC350 report is {REPORT_SIZE} bytes (or {REPORT_SIZE + 1} with report ID 0), "
            f"got {len(report)} bytes"
        )
    return report


@dataclass
class _Partial:
    flags: Flags
    sequence: int
    length: int
    content: bytearray = field(default_factory=bytearray)


@dataclass(frozen=True)
class ReceivedMessage:
    """A message as the device reassembled it.

    flags, sequence, length: header fields as received; body: the ``length`` body bytes
    (opcode + payload) — shorter than ``length`` never happens; ``oversize`` is True when
    the length field exceeded 512 bytes (the body is then truncated to what was kept).
    """

    flags: Flags
    sequence: int
    length: int
    body: bytes
    oversize: bool = False

    @property
    def opcode(self) -> int | None:
        """The 16-bit opcode, or None if the body is shorter than 2 bytes."""
        return int.from_bytes(self.body[:2], "little") if len(self.body) >= 2 else None

    @property
    def payload(self) -> bytes:
        """Body bytes after the opcode."""
        return self.body[2:]


class MessageAssembler:
    """Reassembles host messages from the reports the device receives (device side).

    Feed every OUT report to :meth:`feed`; it returns a :class:`ReceivedMessage` when the
    last report of a message has arrived, else None. Continuation reports are recognised
    only by the state (a message still incomplete), exactly as the device must do, since
    they carry no header. A message whose length field exceeds 512 bytes is still consumed
    report by report (so that the stream stays in step) and returned with ``oversize`` set.
    """

    def __init__(self) -> None:
        self._partial: _Partial | None = None

    @property
    def in_progress(self) -> bool:
        """True while a multi-report message is incomplete."""
        return self._partial is not None

    def reset(self) -> None:
        """Drop any incomplete message (a USB reset does this)."""
        self._partial = None

    def feed(self, report: bytes) -> ReceivedMessage | None:
        """Take one OUT report (64 bytes, or 65 with report ID 0). Raises DmdProtocolError
        for a report of another size."""
        raw = strip_report_id(report)
        if self._partial is None:
            length = int.from_bytes(raw[2:4], "little")
            self._partial = _Partial(Flags.from_byte(raw[0]), raw[1], length)
            self._partial.content += raw[
                HEADER_SIZE : HEADER_SIZE + min(length, FIRST_REPORT_CAPACITY)
            ]
        else:
            missing = self._partial.length - len(self._partial.content)
            self._partial.content += raw[: min(missing, REPORT_SIZE)]
        p = self._partial
        if len(p.content) < p.length:
            return None
        self._partial = None
        oversize = p.length > MAX_BODY_SIZE
        body = bytes(p.content[:MAX_BODY_SIZE]) if oversize else bytes(p.content)
        return ReceivedMessage(p.flags, p.sequence, p.length, body, oversize)


@dataclass(frozen=True)
class ReplyHeader:
    """Header of the first report of a reply: flags, sequence, data length (bytes)."""

    flags: Flags
    sequence: int
    length: int

    @property
    def reports(self) -> int:
        """How many reports the whole reply spans."""
        return reports_needed(self.length)


def decode_reply_header(report: bytes) -> ReplyHeader:
    """Header fields of the first report of a reply. Raises DmdProtocolError for a report
    of the wrong size or a length field over 512 bytes."""
    raw = bytes(report)
    if len(raw) != REPORT_SIZE:
        raise DmdProtocolError(f"a DLPC350 reply report is {REPORT_SIZE} bytes, got {len(raw)}")
    length = int.from_bytes(raw[2:4], "little")
    if length > MAX_BODY_SIZE:
        raise DmdProtocolError(
            f"reply length field {length} exceeds the maximum of {MAX_BODY_SIZE} bytes"
        )
    return ReplyHeader(Flags.from_byte(raw[0]), raw[1], length)


def decode_reply(reports: list[bytes]) -> Reply:
    """A reply from all of its reports (first with header, then continuations). Raises
    DmdProtocolError when the number of reports does not match the length field."""
    if not reports:
        raise DmdProtocolError("no report to decode")
    head = decode_reply_header(reports[0])
    if len(reports) != head.reports:
        raise DmdProtocolError(
            f"reply of {head.length} data bytes needs {head.reports} reports, got {len(reports)}"
        )
    content = bytes(reports[0][HEADER_SIZE:]) + b"".join(bytes(r) for r in reports[1:])
    return Reply(head.flags, head.sequence, content[: head.length])


def decode_message(reports: list[bytes]) -> ReceivedMessage:
    """A host message from all of its reports (a convenience over :class:`MessageAssembler`
    for tests and logs). Raises DmdProtocolError if the reports do not make exactly one
    message."""
    asm = MessageAssembler()
    out: ReceivedMessage | None = None
    for k, r in enumerate(reports):
        if out is not None:
            raise DmdProtocolError(f"report {k} is left over after a complete message")
        out = asm.feed(r)
    if out is None:
        raise DmdProtocolError("the reports end inside a message")
    return out
