"""Typed DLPC350 commands: opcodes, payload encodings and reply decodings.

Each :class:`Command` knows its opcode, its payload and reply sizes, how to turn a Python
value into payload bytes (``encode``) and reply bytes back into a value (``decode``), and
builds the :class:`~angvel.drivers.dmd.protocol.Message` for a write or a read. Values are enums
and small frozen dataclasses in the device's own units (µs, LUT entry counts, raw PWM bytes);
every constructor checks that the value can be put on the wire and raises
:class:`~angvel.drivers.dmd.errors.DmdParameterError` naming it otherwise.

Wire encodings follow the facts sheet (``shared/facts/DLPC350.md`` §2), which paraphrases TI's
DLPC350 API. The device's *rules* (minimum exposure per bit depth, the 230 µs gap, VSYNC
budget) are not checked here but in :mod:`angvel.drivers.dmd.sequence`, so that a driver test can
still send a sequence the device rejects and see the device's own verdict.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Any, Callable

from angvel.drivers.dmd.errors import DmdParameterError, DmdProtocolError
from angvel.drivers.dmd.protocol import MAX_BODY_SIZE, Message

#: Marks a payload or reply whose size varies (mailbox data, firmware tag).
VARIABLE = -1


class Opcode(IntEnum):
    """DLPC350 command numbers, written 0xCMD2CMD3."""

    POWER_CONTROL = 0x0200
    VERSION = 0x0205
    DMD_PARK = 0x0609
    SOFTWARE_RESET = 0x0802
    LED_CURRENT = 0x0B01
    BUFFER_FREEZE = 0x100A
    INPUT_SOURCE = 0x1A00
    LED_ENABLE = 0x1A07
    HARDWARE_STATUS = 0x1A0A
    SYSTEM_STATUS = 0x1A0B
    MAIN_STATUS = 0x1A0C
    VALIDATE = 0x1A1A
    DISPLAY_MODE = 0x1A1B
    TRIG_OUT1 = 0x1A1D
    TRIG_OUT2 = 0x1A1E
    PATTERN_SOURCE = 0x1A22
    TRIGGER_MODE = 0x1A23
    SEQUENCE_START_STOP = 0x1A24
    EXPOSURE_FRAME_PERIOD = 0x1A29
    PATTERN_CONFIG = 0x1A31
    MAILBOX_ADDRESS = 0x1A32
    MAILBOX_CONTROL = 0x1A33
    MAILBOX_DATA = 0x1A34
    FIRMWARE_TAG = 0x1AFF


def opcode_name(opcode: int) -> str:
    """A readable name for ``opcode`` ("SEQUENCE_START_STOP (0x1A24)", or just the hex)."""
    try:
        return f"{Opcode(opcode).name} (0x{opcode:04X})"
    except ValueError:
        return f"0x{opcode:04X}"


# --- small value types -------------------------------------------------------------------


class PowerMode(IntEnum):
    """0x0200: normal operation or standby (DMD interface powered down)."""

    NORMAL = 0
    STANDBY = 1


class DisplayMode(IntEnum):
    """0x1A1B: video mode (scaled, processed) or pattern mode (bit planes 1:1)."""

    VIDEO = 0
    PATTERN = 1


class InputSource(IntEnum):
    """0x1A00 bits 2:0: the video-mode input."""

    PARALLEL = 0  # parallel RGB port, i.e. HDMI on the EVM
    TEST_PATTERN = 1
    FLASH_SPLASH = 2
    FPD_LINK = 3


class PortWidth(IntEnum):
    """0x1A00 bits 5:3: parallel-port bits per pixel."""

    BITS_30 = 0
    BITS_24 = 1
    BITS_20 = 2
    BITS_16 = 3
    BITS_10 = 4
    BITS_8 = 5


class PatternSource(IntEnum):
    """0x1A22: where pattern-mode bit planes come from (1 and 2 are reserved)."""

    VIDEO_PORT = 0
    FLASH = 3


class TriggerMode(IntEnum):
    """0x1A23: what advances the pattern sequence."""

    VSYNC = 0
    INTERNAL_OR_EXTERNAL = 1
    TRIG_IN_PAIRS = 2
    VAR_EXPOSURE_INTERNAL_EXTERNAL = 3
    VAR_EXPOSURE_VSYNC = 4


class SequenceAction(IntEnum):
    """0x1A24: stop (next start restarts from the first entry), pause (resume on the
    current entry) or start. The read-back uses the same values as a state."""

    STOP = 0
    PAUSE = 1
    START = 2


class MailboxTarget(IntEnum):
    """0x1A33: which LUT the mailbox (0x1A34) writes into; CLOSED closes it."""

    CLOSED = 0
    IMAGE_LUT = 1
    PATTERN_LUT = 2
    VAR_EXPOSURE_LUT = 3


class LutTrigger(IntEnum):
    """Pattern LUT entry bits 1:0. In VSYNC trigger mode EXTERNAL_POSITIVE means "wait for
    VSYNC"; NONE continues straight from the previous entry."""

    INTERNAL = 0
    EXTERNAL_POSITIVE = 1
    EXTERNAL_NEGATIVE = 2
    NONE = 3


def _int_in(name: str, value: Any, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise DmdParameterError(f"{name} must be an integer {low}..{high}, got {value!r}")
    return int(value)


def _enum(cls: type[IntEnum], name: str, value: Any) -> Any:
    try:
        return cls(value)
    except ValueError:
        allowed = ", ".join(f"{m.value} ({m.name})" for m in cls)
        raise DmdParameterError(f"{name} must be one of {allowed}; got {value!r}") from None


@dataclass(frozen=True)
class InputSourceSetting:
    """0x1A00: video input source and parallel-port width."""

    source: InputSource = InputSource.PARALLEL
    port_width: PortWidth = PortWidth.BITS_24

    def __post_init__(self) -> None:
        object.__setattr__(self, "source", _enum(InputSource, "input source", self.source))
        object.__setattr__(self, "port_width", _enum(PortWidth, "port width", self.port_width))

    def to_bytes(self) -> bytes:
        """1 byte: bits 2:0 source, bits 5:3 width."""
        return bytes([int(self.source) | (int(self.port_width) << 3)])

    @classmethod
    def from_bytes(cls, data: bytes) -> "InputSourceSetting":
        """Decode 1 byte. Raises DmdParameterError for reserved field values."""
        return cls(data[0] & 0x07, (data[0] >> 3) & 0x07)


_U32 = 0xFFFF_FFFF


@dataclass(frozen=True)
class ExposurePeriod:
    """0x1A29: pattern exposure and frame period, µs (integers 1..2³²−1).

    Only the wire range is checked here; the device's rules (exposure ≤ period, the 230 µs
    gap, minimum exposure per bit depth) live in :mod:`angvel.drivers.dmd.sequence`.
    """

    exposure_us: int
    period_us: int

    def __post_init__(self) -> None:
        _int_in("exposure_us", self.exposure_us, 1, _U32)
        _int_in("period_us", self.period_us, 1, _U32)

    def to_bytes(self) -> bytes:
        """8 bytes: exposure then period, each LE u32."""
        return self.exposure_us.to_bytes(4, "little") + self.period_us.to_bytes(4, "little")

    @classmethod
    def from_bytes(cls, data: bytes) -> "ExposurePeriod":
        """Decode 8 bytes."""
        return cls(int.from_bytes(data[0:4], "little"), int.from_bytes(data[4:8], "little"))


@dataclass(frozen=True)
class PatternConfig:
    """0x1A31: how the pattern LUT is executed.

    lut_entries: pattern LUT entries used (1–128); repeat: loop the sequence (False: play
    once); patterns_per_trig_out2: patterns per TRIG_OUT2 pulse (1–256); image_lut_entries:
    image-index LUT entries (1–64, only used with the flash source). All four are sent
    minus one.
    """

    lut_entries: int
    repeat: bool = True
    patterns_per_trig_out2: int | None = None
    image_lut_entries: int = 1

    def __post_init__(self) -> None:
        _int_in("lut_entries", self.lut_entries, 1, 128)
        if self.patterns_per_trig_out2 is None:
            object.__setattr__(self, "patterns_per_trig_out2", self.lut_entries)
        _int_in("patterns_per_trig_out2", self.patterns_per_trig_out2, 1, 256)
        _int_in("image_lut_entries", self.image_lut_entries, 1, 64)
        object.__setattr__(self, "repeat", bool(self.repeat))

    def to_bytes(self) -> bytes:
        """4 bytes: [0] bits 6:0 entries−1; [1] bit 0 repeat; [2] TRIG_OUT2 patterns−1;
        [3] bits 5:0 image entries−1."""
        return bytes(
            [
                self.lut_entries - 1,
                1 if self.repeat else 0,
                self.patterns_per_trig_out2 - 1,  # type: ignore[operator]
                self.image_lut_entries - 1,
            ]
        )

    @classmethod
    def from_bytes(cls, data: bytes) -> "PatternConfig":
        """Decode 4 bytes (reserved bits ignored)."""
        return cls((data[0] & 0x7F) + 1, bool(data[1] & 0x01), data[2] + 1, (data[3] & 0x3F) + 1)


@dataclass(frozen=True)
class PatternLutEntry:
    """One 24-bit pattern LUT entry (sent LSB first as 3 bytes).

    trigger: bits 1:0; pattern_number: bits 7:2 (0–63; meaning depends on bit depth: for
    1 bit, 0–7 = G0–G7, 8–15 = R0–R7, 16–23 = B0–B7, 24 black; 0x3F no pattern);
    bit_depth: bits 11:8 (the device accepts 1–8; 0 is what an unwritten entry holds);
    leds: bits 14:12, bit 0 red, bit 1 green, bit 2 blue; invert: bit 16; black_fill:
    bit 17 (black after the pattern, needs 230 µs); buffer_swap: bit 18 (switch to the
    other 24-plane buffer, i.e. the next video frame); trig_out_prev: bit 19 (TRIG_OUT1
    stays high from the previous entry).
    """

    trigger: LutTrigger
    pattern_number: int
    bit_depth: int = 1
    leds: int = 0b111
    invert: bool = False
    black_fill: bool = False
    buffer_swap: bool = False
    trig_out_prev: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "trigger", _enum(LutTrigger, "LUT trigger", self.trigger))
        _int_in("pattern_number", self.pattern_number, 0, 63)
        _int_in("bit_depth", self.bit_depth, 0, 15)
        _int_in("leds", self.leds, 0, 7)
        for name in ("invert", "black_fill", "buffer_swap", "trig_out_prev"):
            object.__setattr__(self, name, bool(getattr(self, name)))

    def to_word(self) -> int:
        """The 24-bit LUT word."""
        return (
            int(self.trigger)
            | (self.pattern_number << 2)
            | (self.bit_depth << 8)
            | (self.leds << 12)
            | (int(self.invert) << 16)
            | (int(self.black_fill) << 17)
            | (int(self.buffer_swap) << 18)
            | (int(self.trig_out_prev) << 19)
        )

    def to_bytes(self) -> bytes:
        """3 bytes, least significant first."""
        return self.to_word().to_bytes(3, "little")

    @classmethod
    def from_bytes(cls, data: bytes) -> "PatternLutEntry":
        """Decode 3 bytes (reserved bits 15 and 23:20 ignored)."""
        w = int.from_bytes(data[:3], "little")
        return cls(
            LutTrigger(w & 0x3),
            (w >> 2) & 0x3F,
            (w >> 8) & 0xF,
            (w >> 12) & 0x7,
            bool(w >> 16 & 1),
            bool(w >> 17 & 1),
            bool(w >> 18 & 1),
            bool(w >> 19 & 1),
        )


#: Bytes per pattern LUT entry in a mailbox write.
PATTERN_ENTRY_SIZE = 3


def encode_pattern_lut(entries: tuple[PatternLutEntry, ...] | list[PatternLutEntry]) -> bytes:
    """Mailbox payload for consecutive pattern LUT entries (3 bytes each, ≤ 128 entries,
    ≤ 170 per message). Raises DmdParameterError for an empty or too long list."""
    n = len(entries)
    if not 1 <= n <= 128:
        raise DmdParameterError(f"a pattern LUT has 1..128 entries, got {n}")
    data = b"".join(e.to_bytes() for e in entries)
    if len(data) + 2 > MAX_BODY_SIZE:
        raise DmdParameterError(
            f"{n} LUT entries ({len(data)} bytes) do not fit in one {MAX_BODY_SIZE}-byte message"
        )
    return data


def decode_pattern_lut(data: bytes) -> tuple[PatternLutEntry, ...]:
    """Pattern LUT entries from mailbox data (a multiple of 3 bytes). Raises
    DmdProtocolError otherwise."""
    if len(data) % PATTERN_ENTRY_SIZE:
        raise DmdProtocolError(f"pattern LUT data of {len(data)} bytes is not a multiple of 3")
    return tuple(PatternLutEntry.from_bytes(data[k : k + 3]) for k in range(0, len(data), 3))


@dataclass(frozen=True)
class ValidationResult:
    """0x1A1A read-back: the device's verdict on the configured sequence.

    busy (bit 7): validation still running; exposure_period_invalid (bit 0);
    pattern_number_invalid (bit 1); trig_out1_overlap (bit 2, warning: continuous TRIG_OUT1
    or overlapping black); post_vector_missing (bit 3, warning: black vector missing before
    an externally triggered entry); period_gap_short (bit 4, warning: period − exposure
    < 230 µs).
    """

    busy: bool = False
    exposure_period_invalid: bool = False
    pattern_number_invalid: bool = False
    trig_out1_overlap: bool = False
    post_vector_missing: bool = False
    period_gap_short: bool = False

    _BITS = (
        ("exposure_period_invalid", 0, "exposure or frame period invalid"),
        ("pattern_number_invalid", 1, "pattern number invalid"),
        ("trig_out1_overlap", 2, "warning: continuous TRIG_OUT1 or overlapping black"),
        ("post_vector_missing", 3, "warning: black vector missing before an external trigger"),
        ("period_gap_short", 4, "warning: frame period − exposure < 230 µs"),
    )

    @property
    def ok(self) -> bool:
        """True when finished without an error bit (warnings allowed): the sequence may start."""
        return not (self.busy or self.exposure_period_invalid or self.pattern_number_invalid)

    @property
    def errors(self) -> tuple[str, ...]:
        """Descriptions of the error bits set (bits 0 and 1)."""
        return tuple(d for name, bit, d in self._BITS if bit < 2 and getattr(self, name))

    @property
    def warnings(self) -> tuple[str, ...]:
        """Descriptions of the warning bits set (bits 2–4)."""
        return tuple(d for name, bit, d in self._BITS if bit >= 2 and getattr(self, name))

    def to_bytes(self) -> bytes:
        """1 byte."""
        v = 0x80 if self.busy else 0
        for name, bit, _ in self._BITS:
            if getattr(self, name):
                v |= 1 << bit
        return bytes([v])

    @classmethod
    def from_bytes(cls, data: bytes) -> "ValidationResult":
        """Decode 1 byte (bits 6:5 reserved)."""
        b = data[0]
        return cls(bool(b & 0x80), *(bool(b >> bit & 1) for _, bit, _ in cls._BITS))


@dataclass(frozen=True)
class HardwareStatus:
    """0x1A0A: bit 0 initialisation done; bit 2 DMD reset-controller error; bit 3 forced
    swap error; bit 6 sequencer abort; bit 7 sequencer error. Healthy idle value 0x01."""

    init_done: bool = True
    dmd_reset_error: bool = False
    forced_swap_error: bool = False
    sequencer_abort: bool = False
    sequencer_error: bool = False

    @property
    def healthy(self) -> bool:
        """Initialised and no error bit set."""
        return self.init_done and not (
            self.dmd_reset_error
            or self.forced_swap_error
            or self.sequencer_abort
            or self.sequencer_error
        )

    def to_bytes(self) -> bytes:
        """1 byte."""
        return bytes(
            [
                int(self.init_done)
                | int(self.dmd_reset_error) << 2
                | int(self.forced_swap_error) << 3
                | int(self.sequencer_abort) << 6
                | int(self.sequencer_error) << 7
            ]
        )

    @classmethod
    def from_bytes(cls, data: bytes) -> "HardwareStatus":
        """Decode 1 byte."""
        b = data[0]
        return cls(
            bool(b & 1), bool(b >> 2 & 1), bool(b >> 3 & 1), bool(b >> 6 & 1), bool(b >> 7 & 1)
        )


@dataclass(frozen=True)
class SystemStatus:
    """0x1A0B: bit 0 internal memory test passed."""

    memory_test_passed: bool = True

    def to_bytes(self) -> bytes:
        """1 byte."""
        return bytes([int(self.memory_test_passed)])

    @classmethod
    def from_bytes(cls, data: bytes) -> "SystemStatus":
        """Decode 1 byte."""
        return cls(bool(data[0] & 1))


@dataclass(frozen=True)
class MainStatus:
    """0x1A0C: bit 0 DMD parked; bit 1 sequencer running; bit 2 frame buffer frozen;
    bit 3 gamma correction on."""

    dmd_parked: bool = False
    sequencer_running: bool = False
    buffer_frozen: bool = False
    gamma_enabled: bool = False

    def to_bytes(self) -> bytes:
        """1 byte."""
        return bytes(
            [
                int(self.dmd_parked)
                | int(self.sequencer_running) << 1
                | int(self.buffer_frozen) << 2
                | int(self.gamma_enabled) << 3
            ]
        )

    @classmethod
    def from_bytes(cls, data: bytes) -> "MainStatus":
        """Decode 1 byte."""
        b = data[0]
        return cls(bool(b & 1), bool(b >> 1 & 1), bool(b >> 2 & 1), bool(b >> 3 & 1))


@dataclass(frozen=True)
class FirmwareVersion:
    """One version word: major (bits 31:24), minor (23:16), patch (15:0)."""

    major: int
    minor: int
    patch: int

    def __post_init__(self) -> None:
        _int_in("major", self.major, 0, 255)
        _int_in("minor", self.minor, 0, 255)
        _int_in("patch", self.patch, 0, 0xFFFF)

    def to_word(self) -> int:
        """The u32 word."""
        return self.major << 24 | self.minor << 16 | self.patch

    @classmethod
    def from_word(cls, w: int) -> "FirmwareVersion":
        """Decode a u32 word."""
        return cls(w >> 24 & 0xFF, w >> 16 & 0xFF, w & 0xFFFF)

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}.{self.patch}"


@dataclass(frozen=True)
class Version:
    """0x0205: application, API, software-configuration and sequence-configuration versions."""

    application: FirmwareVersion
    api: FirmwareVersion
    software_config: FirmwareVersion
    sequence_config: FirmwareVersion

    def to_bytes(self) -> bytes:
        """16 bytes: four LE u32 words."""
        return b"".join(
            v.to_word().to_bytes(4, "little")
            for v in (self.application, self.api, self.software_config, self.sequence_config)
        )

    @classmethod
    def from_bytes(cls, data: bytes) -> "Version":
        """Decode 16 bytes."""
        words = [int.from_bytes(data[k : k + 4], "little") for k in range(0, 16, 4)]
        return cls(*(FirmwareVersion.from_word(w) for w in words))

    def __str__(self) -> str:
        return (
            f"application {self.application}, API {self.api}, software config "
            f"{self.software_config}, sequence config {self.sequence_config}"
        )


@dataclass(frozen=True)
class LedEnable:
    """0x1A07: LED enables; sequencer_controlled lets pattern LUT entries pick the LEDs."""

    red: bool = False
    green: bool = False
    blue: bool = False
    sequencer_controlled: bool = True

    def to_bytes(self) -> bytes:
        """1 byte: bit 0 red, 1 green, 2 blue, 3 sequencer-controlled."""
        return bytes(
            [
                int(self.red)
                | int(self.green) << 1
                | int(self.blue) << 2
                | int(self.sequencer_controlled) << 3
            ]
        )

    @classmethod
    def from_bytes(cls, data: bytes) -> "LedEnable":
        """Decode 1 byte."""
        b = data[0]
        return cls(bool(b & 1), bool(b >> 1 & 1), bool(b >> 2 & 1), bool(b >> 3 & 1))


@dataclass(frozen=True)
class LedCurrent:
    """0x0B01: LED PWM bytes (0–255) as they go on the wire. On the EVM the PWM is inverted
    (TI's SDK sends 255 − current), so the caller decides what a value means."""

    red: int
    green: int
    blue: int

    def __post_init__(self) -> None:
        for name in ("red", "green", "blue"):
            _int_in(f"LED current {name}", getattr(self, name), 0, 255)

    def to_bytes(self) -> bytes:
        """3 bytes R, G, B."""
        return bytes([self.red, self.green, self.blue])

    @classmethod
    def from_bytes(cls, data: bytes) -> "LedCurrent":
        """Decode 3 bytes."""
        return cls(data[0], data[1], data[2])


@dataclass(frozen=True)
class TrigOut1:
    """0x1A1D: TRIG_OUT1 polarity and edge delays (raw device delay codes 0–255)."""

    invert: bool = False
    rising_delay: int = 0xBB
    falling_delay: int = 0xBB

    def __post_init__(self) -> None:
        _int_in("rising_delay", self.rising_delay, 0, 255)
        _int_in("falling_delay", self.falling_delay, 0, 255)

    def to_bytes(self) -> bytes:
        """3 bytes: invert, rising delay, falling delay."""
        return bytes([int(self.invert), self.rising_delay, self.falling_delay])

    @classmethod
    def from_bytes(cls, data: bytes) -> "TrigOut1":
        """Decode 3 bytes."""
        return cls(bool(data[0] & 1), data[1], data[2])


@dataclass(frozen=True)
class TrigOut2:
    """0x1A1E: TRIG_OUT2 polarity and rising-edge delay (raw code 0–255)."""

    invert: bool = False
    rising_delay: int = 0xBB

    def __post_init__(self) -> None:
        _int_in("rising_delay", self.rising_delay, 0, 255)

    def to_bytes(self) -> bytes:
        """2 bytes: invert, rising delay."""
        return bytes([int(self.invert), self.rising_delay])

    @classmethod
    def from_bytes(cls, data: bytes) -> "TrigOut2":
        """Decode 2 bytes."""
        return cls(bool(data[0] & 1), data[1])


def _decode_tag(data: bytes) -> str:
    return data.split(b"\x00", 1)[0].decode("ascii", errors="replace")


def _encode_tag(tag: str) -> bytes:
    raw = tag.encode("ascii")
    if len(raw) > 31:
        raise DmdParameterError(f"firmware tag must be ≤ 31 ASCII characters, got {tag!r}")
    return raw + b"\x00"


# --- the command table -------------------------------------------------------------------


@dataclass(frozen=True)
class Command:
    """One DLPC350 command.

    opcode; write_size / read_size: payload bytes of a write and data bytes of a read
    reply (None: the command cannot be written / read; VARIABLE: size varies);
    encode: value → payload bytes; decode: reply data → value; acked: writes ask for an
    acknowledgement (False for commands after which the device drops off the bus);
    retry_safe: resending after a lost reply does no harm (False when a write advances
    device state, e.g. the mailbox address).
    """

    opcode: int
    write_size: int | None
    read_size: int | None
    encode: Callable[[Any], bytes] | None = None
    decode: Callable[[bytes], Any] | None = None
    acked: bool = True
    retry_safe: bool = True

    @property
    def name(self) -> str:
        """The opcode's name and number."""
        return opcode_name(self.opcode)

    def write(self, value: Any = None, sequence: int = 0) -> Message:
        """The write message for ``value``. Raises DmdParameterError if the command cannot
        be written or the value does not encode to the expected size."""
        if self.write_size is None:
            raise DmdParameterError(f"{self.name} cannot be written")
        payload = self.encode(value) if self.encode is not None else b""
        if self.write_size != VARIABLE and len(payload) != self.write_size:
            raise DmdParameterError(
                f"{self.name} takes {self.write_size} payload bytes, value {value!r} gives {len(payload)}"
            )
        return Message(self.opcode, payload, read=False, reply=self.acked, sequence=sequence)

    def read(self, sequence: int = 0) -> Message:
        """The read message. Raises DmdParameterError if the command cannot be read."""
        if self.read_size is None:
            raise DmdParameterError(f"{self.name} cannot be read")
        return Message(self.opcode, b"", read=True, reply=True, sequence=sequence)

    def parse(self, data: bytes) -> Any:
        """Decode reply data. Raises DmdProtocolError for a reply of the wrong size."""
        if self.read_size is None or self.decode is None:
            raise DmdProtocolError(f"{self.name} has no read reply")
        if self.read_size != VARIABLE and len(data) != self.read_size:
            raise DmdProtocolError(
                f"{self.name} reply must have {self.read_size} data bytes, got {len(data)}"
            )
        if not data:
            raise DmdProtocolError(f"{self.name} reply is empty")
        return self.decode(bytes(data))


def _byte_enum(
    cls: type[IntEnum], label: str
) -> tuple[Callable[[Any], bytes], Callable[[bytes], Any]]:
    def enc(v: Any) -> bytes:
        return bytes([int(_enum(cls, label, v))])

    def dec(d: bytes) -> Any:
        try:
            return cls(d[0])
        except ValueError:
            raise DmdProtocolError(f"{label} read back as undefined value {d[0]}") from None

    return enc, dec


def _bool_byte(label: str) -> tuple[Callable[[Any], bytes], Callable[[bytes], bool]]:
    def enc(v: Any) -> bytes:
        if not isinstance(v, bool):
            raise DmdParameterError(f"{label} must be True or False, got {v!r}")
        return bytes([int(v)])

    return enc, lambda d: bool(d[0] & 1)


def _power_decode(d: bytes) -> PowerMode:
    # TI's GetPowerMode treats any of bits 1:0 set as standby.
    return PowerMode.STANDBY if d[0] & 0x03 else PowerMode.NORMAL


def _mailbox_address(v: Any) -> bytes:
    return bytes([_int_in("mailbox address", v, 0, 127)])


def _validate_write(v: Any) -> bytes:
    # The value is not used by the device; TI and pycrafter4500 send 0.
    return b"\x00"


def _mailbox_data(v: Any) -> bytes:
    if isinstance(v, (bytes, bytearray)):
        if not 1 <= len(v) <= MAX_BODY_SIZE - 2:
            raise DmdParameterError(f"mailbox data must be 1..510 bytes, got {len(v)}")
        return bytes(v)
    return encode_pattern_lut(tuple(v))


POWER_CONTROL = Command(
    Opcode.POWER_CONTROL, 1, 1, _byte_enum(PowerMode, "power mode")[0], _power_decode
)
VERSION = Command(Opcode.VERSION, None, 16, None, Version.from_bytes)
DMD_PARK = Command(Opcode.DMD_PARK, 1, None, _bool_byte("DMD park")[0], None)
SOFTWARE_RESET = Command(Opcode.SOFTWARE_RESET, 0, None, None, None, acked=False, retry_safe=False)
LED_CURRENT = Command(Opcode.LED_CURRENT, 3, 3, LedCurrent.to_bytes, LedCurrent.from_bytes)
BUFFER_FREEZE = Command(Opcode.BUFFER_FREEZE, 1, 1, *_bool_byte("buffer freeze"))
INPUT_SOURCE = Command(
    Opcode.INPUT_SOURCE, 1, 1, InputSourceSetting.to_bytes, InputSourceSetting.from_bytes
)
LED_ENABLE = Command(Opcode.LED_ENABLE, 1, 1, LedEnable.to_bytes, LedEnable.from_bytes)
HARDWARE_STATUS = Command(Opcode.HARDWARE_STATUS, None, 1, None, HardwareStatus.from_bytes)
SYSTEM_STATUS = Command(Opcode.SYSTEM_STATUS, None, 1, None, SystemStatus.from_bytes)
MAIN_STATUS = Command(Opcode.MAIN_STATUS, None, 1, None, MainStatus.from_bytes)
VALIDATE = Command(Opcode.VALIDATE, 1, 1, _validate_write, ValidationResult.from_bytes)
DISPLAY_MODE = Command(Opcode.DISPLAY_MODE, 1, 1, *_byte_enum(DisplayMode, "display mode"))
TRIG_OUT1 = Command(Opcode.TRIG_OUT1, 3, 3, TrigOut1.to_bytes, TrigOut1.from_bytes)
TRIG_OUT2 = Command(Opcode.TRIG_OUT2, 2, 2, TrigOut2.to_bytes, TrigOut2.from_bytes)
PATTERN_SOURCE = Command(Opcode.PATTERN_SOURCE, 1, 1, *_byte_enum(PatternSource, "pattern source"))
TRIGGER_MODE = Command(Opcode.TRIGGER_MODE, 1, 1, *_byte_enum(TriggerMode, "trigger mode"))
SEQUENCE_START_STOP = Command(
    Opcode.SEQUENCE_START_STOP, 1, 1, *_byte_enum(SequenceAction, "sequence action")
)
EXPOSURE_FRAME_PERIOD = Command(
    Opcode.EXPOSURE_FRAME_PERIOD, 8, 8, ExposurePeriod.to_bytes, ExposurePeriod.from_bytes
)
PATTERN_CONFIG = Command(
    Opcode.PATTERN_CONFIG, 4, 4, PatternConfig.to_bytes, PatternConfig.from_bytes
)
MAILBOX_ADDRESS = Command(Opcode.MAILBOX_ADDRESS, 1, 1, _mailbox_address, lambda d: d[0] & 0x7F)
MAILBOX_CONTROL = Command(Opcode.MAILBOX_CONTROL, 1, 1, *_byte_enum(MailboxTarget, "mailbox"))
# Writing data advances the device's mailbox address, so a blind resend would shift the LUT.
MAILBOX_DATA = Command(
    Opcode.MAILBOX_DATA, VARIABLE, VARIABLE, _mailbox_data, bytes, retry_safe=False
)
FIRMWARE_TAG = Command(Opcode.FIRMWARE_TAG, None, VARIABLE, _encode_tag, _decode_tag)

#: Every command this package implements, by opcode.
COMMANDS: dict[int, Command] = {
    c.opcode: c
    for c in (
        POWER_CONTROL,
        VERSION,
        DMD_PARK,
        SOFTWARE_RESET,
        LED_CURRENT,
        BUFFER_FREEZE,
        INPUT_SOURCE,
        LED_ENABLE,
        HARDWARE_STATUS,
        SYSTEM_STATUS,
        MAIN_STATUS,
        VALIDATE,
        DISPLAY_MODE,
        TRIG_OUT1,
        TRIG_OUT2,
        PATTERN_SOURCE,
        TRIGGER_MODE,
        SEQUENCE_START_STOP,
        EXPOSURE_FRAME_PERIOD,
        PATTERN_CONFIG,
        MAILBOX_ADDRESS,
        MAILBOX_CONTROL,
        MAILBOX_DATA,
        FIRMWARE_TAG,
    )
}

#: DLPC900 pattern-on-the-fly opcodes; the DLPC350 does not have them (images cannot be
#: loaded over USB at run time), so the emulator refuses them.
DLPC900_ONLY_OPCODES = (0x1A2A, 0x1A2B)
