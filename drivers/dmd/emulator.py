"""A simulated DLPC350 controller: the firmware's side of the USB protocol and its state.

:class:`SimulatedDlpc350` receives OUT reports exactly as the device does (header + body,
header-less continuations, 65-byte hidapi writes with report ID 0), reassembles messages,
executes them against a state kept in the device's wire encodings, and queues reply reports
only when the host asked for a reply. It follows the emulator list of the facts sheet
(``shared/facts/DLPC350.md`` §6):

* NACK (flag bit 5) for unknown opcodes (including the DLPC900-only 0x1A2A/0x1A2B), wrong
  payload sizes, out-of-range values, bodies over 512 bytes, other destinations, mailbox
  writes with the mailbox closed, configuration changes while the sequence runs
  (configurable), and commands sent in standby or while waking;
* validation (0x1A1A) is busy for a configurable time and then reports bits 0–4 from the
  device's rules; any later configuration change makes the result stale;
* start (0x1A24 = 2) only in pattern mode after a good, current validation; main status bit 1
  while running; pause keeps the position; software reset (0x0802) reboots to defaults and
  drops off the bus for a while; a USB reset keeps the state;
* :meth:`SimulatedDlpc350.mirror_states` turns a packed 24-bit video frame and the LUT into the
  sequence of binary mirror images the DMD shows, for the virtual bench; a frame repeated at
  the next VSYNC (a held video frame) gives the very same mirror images again, not new ones.

The USB side and the video port may be used from different threads (the driver's commands on
one, VSYNCs from a screen or a simulated DAQ on another), as on the real controller: each
report and each video frame is handled whole, under one lock.

The USB side (descriptors, endpoints, kernel driver, faults) is
:class:`angvel.drivers.dmd.emulator_usb.SimulatedDlpc350Backend`. Behaviour the sources leave open is
marked "inference" and kept configurable in :class:`EmulatorBehaviour`.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from angvel.instrument.checks import nonnegative_float, positive_float

from angvel.drivers.dmd import rules
from angvel.drivers.dmd.clock import Clock, MonotonicClock
from angvel.drivers.dmd.errors import DmdError, DmdParameterError
from angvel.drivers.dmd.protocol import (
    MAX_BODY_SIZE,
    Destination,
    Flags,
    MessageAssembler,
    ReceivedMessage,
    Reply,
    encode_reply,
)

#: DMD size, mirrors (columns × rows).
DMD_COLUMNS = 912
DMD_ROWS = 1140

# Opcodes, spelled out here rather than imported so that the device model is written from
# the facts sheet independently of the host-side command table.
_POWER, _VERSION, _PARK, _RESET = 0x0200, 0x0205, 0x0609, 0x0802
_LED_CURRENT, _FREEZE, _INPUT, _LED_ENABLE = 0x0B01, 0x100A, 0x1A00, 0x1A07
_HW_STATUS, _SYS_STATUS, _MAIN_STATUS = 0x1A0A, 0x1A0B, 0x1A0C
_VALIDATE, _DISPLAY_MODE, _TRIG_OUT1, _TRIG_OUT2 = 0x1A1A, 0x1A1B, 0x1A1D, 0x1A1E
_PAT_SOURCE, _TRIG_MODE, _START_STOP, _EXPOSURE = 0x1A22, 0x1A23, 0x1A24, 0x1A29
_PAT_CONFIG, _MB_ADDRESS, _MB_CONTROL, _MB_DATA = 0x1A31, 0x1A32, 0x1A33, 0x1A34
_FW_TAG = 0x1AFF

#: Commands whose change invalidates a previous validation (TI API comments).
_SEQUENCE_CONFIG = (_PAT_SOURCE, _TRIG_MODE, _EXPOSURE, _PAT_CONFIG, _MB_DATA)
#: Commands still answered in standby or while waking from it.
_STANDBY_OK = (_POWER, _VERSION, _HW_STATUS, _SYS_STATUS, _MAIN_STATUS, _FW_TAG)


#: The colour channel (index in an R, G, B frame) of 1-bit pattern numbers 0–7, 8–15 and 16–23:
#: green, red, blue (video-port order G, R, B).
_CHANNEL_OF_GROUP = (1, 0, 2)


def _bit_plane(channel: np.ndarray, bit: int) -> np.ndarray:
    """Bit ``bit`` (0–7) of a contiguous (rows, cols) uint8 ``channel`` as a new bool image.

    The same values as ``(channel >> bit) & 1 == 1``, computed in place in the result's own
    buffer (seen as uint8, where the 0/1 bytes are valid bools): two passes instead of three
    and no temporaries.
    """
    img = np.empty(channel.shape, dtype=bool)
    raw = img.view(np.uint8)
    np.right_shift(channel, np.uint8(bit), out=raw)
    np.bitwise_and(raw, np.uint8(1), out=raw)
    return img


def _same_pixels(a: np.ndarray, b: np.ndarray) -> bool:
    """``np.array_equal`` for two video-port frames of the same shape and dtype. Contiguous
    frames (3 119 040 bytes, a multiple of 8) are compared as 64-bit words: an eighth of the
    element comparisons, and this runs at every VSYNC."""
    if a.flags.c_contiguous and b.flags.c_contiguous and a.nbytes % 8 == 0:
        return bool(np.array_equal(a.reshape(-1).view(np.uint64), b.reshape(-1).view(np.uint64)))
    return bool(np.array_equal(a, b))


class _Refuse(Exception):
    """Internal: the command is refused; the reply gets the NACK bit."""


@dataclass(frozen=True)
class EmulatorBehaviour:
    """Tunable behaviour of the simulated controller (times in s).

    validation_busy_s: how long 0x1A1A reports busy (facts: tens to hundreds of ms);
    wake_s: time to leave standby (≈ 2 s); reboot_s: time off the bus after a software reset;
    state_latency_s: lag before a display-mode or start/stop change shows in the read-back
    (hosts poll at 100 ms); config_while_running: "nack" refuses sequence configuration
    while the sequence runs (TI says stop first; the firmware's real behaviour is
    undocumented), "accept" takes it; drop_wake_ack: do not acknowledge the power command
    that leaves standby (a quirk TI's GUI mentions); video_rate_hz: video-port frame rate
    used for the VSYNC budget; firmware_version: the four version words (app, API,
    software config, sequence config) as (major, minor, patch); firmware_tag: ASCII ≤ 31.
    Raises ParameterError for negative times or unknown options.
    """

    validation_busy_s: float = 0.05
    wake_s: float = 2.0
    reboot_s: float = 3.0
    state_latency_s: float = 0.0
    config_while_running: str = "nack"
    drop_wake_ack: bool = False
    video_rate_hz: float = rules.VIDEO_RATE_HZ
    firmware_version: tuple[tuple[int, int, int], ...] = (
        (3, 0, 0),
        (2, 0, 0),
        (1, 0, 0),
        (1, 0, 0),
    )
    firmware_tag: str = "angvel simulated DLPC350"

    def __post_init__(self) -> None:
        for name in ("validation_busy_s", "wake_s", "reboot_s", "state_latency_s"):
            nonnegative_float(name, getattr(self, name))
        positive_float("video_rate_hz", self.video_rate_hz)
        if self.config_while_running not in ("nack", "accept"):
            raise DmdParameterError(
                f"config_while_running must be 'nack' or 'accept', got {self.config_while_running!r}"
            )
        if len(self.firmware_version) != 4:
            raise DmdParameterError("firmware_version needs four (major, minor, patch) triples")
        if len(self.firmware_tag.encode("ascii")) > 31:
            raise DmdParameterError(
                f"firmware_tag must be ≤ 31 ASCII characters, got {self.firmware_tag!r}"
            )


@dataclass
class _Lagged:
    """A value whose change becomes visible only after a latency."""

    value: int
    previous: int
    visible_at: float = 0.0

    def get(self, now: float) -> int:
        return self.value if now >= self.visible_at else self.previous

    def set(self, value: int, now: float, latency: float) -> None:
        self.previous = self.get(now)
        self.value = value
        self.visible_at = now + latency


@dataclass
class DeviceState:
    """Everything the simulated controller remembers, in wire encodings.

    power: 0 normal / 1 standby; display_mode: 0 video / 1 pattern; input_source: the 0x1A00
    byte; pattern_source: 0 / 3; trigger_mode: 0–4; exposure_us, period_us; pattern_config:
    the four 0x1A31 bytes (minus-one fields); sequence: 0 stopped / 1 paused / 2 running;
    led_enable, led_current, trig_out1, trig_out2: raw bytes; dmd_parked, buffer_frozen,
    gamma: main-status flags; mailbox: 0–3 and mailbox_address; image_lut (64 bytes),
    pattern_lut (128 × 3 bytes); hardware_status, system_status: raw bytes.
    """

    power: int = 0
    display_mode: _Lagged = field(default_factory=lambda: _Lagged(0, 0))
    input_source: int = 0x08  # parallel port, 24 bits
    pattern_source: int = 0
    trigger_mode: int = 0
    exposure_us: int = 16_400  # defaults seen in TI host code (0x4010 / 0x411A)
    period_us: int = 16_666
    pattern_config: bytearray = field(default_factory=lambda: bytearray(4))
    sequence: _Lagged = field(default_factory=lambda: _Lagged(0, 0))
    led_enable: int = 0x08
    led_current: bytearray = field(default_factory=lambda: bytearray([0x97, 0x78, 0x7D]))
    trig_out1: bytearray = field(default_factory=lambda: bytearray([0, 0xBB, 0xBB]))
    trig_out2: bytearray = field(default_factory=lambda: bytearray([0, 0xBB]))
    dmd_parked: bool = False
    buffer_frozen: bool = False
    gamma: bool = False
    mailbox: int = 0
    mailbox_address: int = 0
    image_lut: bytearray = field(default_factory=lambda: bytearray(rules.MAX_IMAGE_LUT_ENTRIES))
    pattern_lut: bytearray = field(
        default_factory=lambda: bytearray(3 * rules.MAX_PATTERN_LUT_ENTRIES)
    )
    hardware_status: int = 0x01
    system_status: int = 0x01

    @property
    def lut_entries(self) -> int:
        """Pattern LUT entries in use (from 0x1A31)."""
        return (self.pattern_config[0] & 0x7F) + 1

    @property
    def repeat(self) -> bool:
        """True when the sequence loops."""
        return bool(self.pattern_config[1] & 1)

    @property
    def image_lut_entries(self) -> int:
        """Image LUT entries in use (from 0x1A31)."""
        return (self.pattern_config[3] & 0x3F) + 1


@dataclass(frozen=True)
class LutWord:
    """One pattern LUT entry as the device decodes it (see facts §2.2)."""

    trigger: int
    pattern_number: int
    bit_depth: int
    leds: int
    invert: bool
    black_fill: bool
    buffer_swap: bool
    trig_out_prev: bool

    @classmethod
    def from_bytes(cls, b: bytes) -> "LutWord":
        """Decode 3 bytes, LSB first."""
        w = b[0] | b[1] << 8 | b[2] << 16
        return cls(
            w & 3,
            w >> 2 & 0x3F,
            w >> 8 & 0xF,
            w >> 12 & 7,
            bool(w >> 16 & 1),
            bool(w >> 17 & 1),
            bool(w >> 18 & 1),
            bool(w >> 19 & 1),
        )


@dataclass(frozen=True, eq=False)
class MirrorState:
    """One pattern as the DMD shows it.

    entry: LUT index; image: (rows, cols) bool, True where a mirror is on (reflects light
    into the optics); exposure_us / period_us: how long it is lit / how long it lasts;
    leds: LED select bits (bit 0 red, 1 green, 2 blue; 0 = dark though mirrors move);
    black_fill: dark for the rest of the period.
    """

    entry: int
    image: np.ndarray
    exposure_us: int
    period_us: int
    leds: int
    black_fill: bool


class SimulatedDlpc350:
    """The simulated controller.

    clock: shared time source (s); behaviour: :class:`EmulatorBehaviour`. Feed OUT reports
    to :meth:`receive`, take IN reports from :meth:`take_report`. ``forced_nacks`` is a
    fault hook: opcodes (or None = any) whose next message is refused.
    """

    def __init__(
        self, clock: Clock | None = None, behaviour: EmulatorBehaviour | None = None
    ) -> None:
        self.clock = clock if clock is not None else MonotonicClock()
        self.behaviour = behaviour if behaviour is not None else EmulatorBehaviour()
        self.state = DeviceState()
        self._assembler = MessageAssembler()
        self._replies: deque[bytes] = deque()
        self.forced_nacks: list[int | None] = []
        #: every message handled, with whether it was refused — for tests and logs.
        self.history: list[tuple[ReceivedMessage, bool]] = []
        self._validation_done_at = 0.0
        self._validation_result = 0
        self._validated_generation = -1
        self._config_generation = 0
        self._wake_until = 0.0
        self._rebooting_until = -1.0
        self._previous_frame: np.ndarray | None = None
        # (the frame, (LUT words, exposure, period), the mirror states shown for it)
        self._shown: tuple[np.ndarray, tuple, list[MirrorState]] | None = None
        self._last_input: np.ndarray | None = None
        self._lock = threading.RLock()

    # --- USB-facing interface ------------------------------------------------------------

    @property
    def on_bus(self) -> bool:
        """False while rebooting after a software reset."""
        return self.clock.now() >= self._rebooting_until

    @property
    def pending_reports(self) -> int:
        """IN reports queued for the host."""
        return len(self._replies)

    def receive(self, report: bytes) -> None:
        """Take one OUT report (64 bytes, or 65 with report ID 0). Raises DmdProtocolError
        for another size (the USB layer turns that into a stall)."""
        with self._lock:
            msg = self._assembler.feed(report)
            if msg is not None:
                self._execute(msg)

    def take_report(self) -> bytes | None:
        """The next IN report, or None if no reply is pending (the host's read then times out)."""
        with self._lock:
            return self._replies.popleft() if self._replies else None

    def discard_reports(self, keep: int) -> None:
        """Drop queued IN reports beyond the first ``keep`` (a lost reply, for fault injection)."""
        with self._lock:
            while len(self._replies) > keep:
                self._replies.pop()

    def usb_reset(self) -> None:
        """A USB bus reset: partial messages and unread replies are lost; the device state
        (mode, LUT, running sequence) survives, as on the EVM."""
        with self._lock:
            self._assembler.reset()
            self._replies.clear()

    def software_reset(self) -> None:
        """Reboot: defaults (video mode, sequence stopped), off the bus for ``reboot_s``."""
        with self._lock:
            self.usb_reset()
            self.state = DeviceState()
            self._validated_generation = -1
            self._config_generation += 1
            self._previous_frame = None
            self._shown = None
            self._last_input = None
            self._rebooting_until = self.clock.now() + self.behaviour.reboot_s

    # --- message execution --------------------------------------------------------------

    def _execute(self, msg: ReceivedMessage) -> None:
        refused = False
        data = b""
        try:
            data = self._dispatch(msg)
        except _Refuse:
            refused = True
        self.history.append((msg, refused))
        if not msg.flags.reply or (msg.opcode == _RESET and not refused):
            # No reply was asked for, or the device has just rebooted off the bus.
            return
        if (
            msg.opcode == _POWER
            and not msg.flags.read
            and not refused
            and self.behaviour.drop_wake_ack
            and self.clock.now() < self._wake_until
        ):
            return
        reply = Reply(
            Flags(read=msg.flags.read, reply=True, nack=refused, destination=msg.flags.destination),
            msg.sequence,
            b"" if refused or not msg.flags.read else data,
        )
        self._replies.extend(encode_reply(reply))

    def _dispatch(self, msg: ReceivedMessage) -> bytes:
        op = msg.opcode
        if msg.oversize or op is None or msg.flags.destination != Destination.PROJECTOR:
            raise _Refuse
        for k, forced in enumerate(self.forced_nacks):
            if forced is None or forced == op:
                del self.forced_nacks[k]
                raise _Refuse
        now = self.clock.now()
        st = self.state
        if op not in _STANDBY_OK and (st.power == 1 or now < self._wake_until):
            raise _Refuse
        if msg.flags.read:
            reader = self._readers().get(op)
            if reader is None:
                raise _Refuse
            out = reader()
            if not out or len(out) > MAX_BODY_SIZE:
                raise _Refuse
            return out
        writer = self._writers().get(op)
        if writer is None:
            raise _Refuse
        size, handler = writer
        if size is not None and len(msg.payload) != size:
            raise _Refuse
        if op in _SEQUENCE_CONFIG + (_DISPLAY_MODE,) and self._running():
            if self.behaviour.config_while_running == "nack":
                raise _Refuse
        handler(msg.payload)
        if op in _SEQUENCE_CONFIG:
            self._config_generation += 1
        return b""

    def _running(self) -> bool:
        return self.state.sequence.value == 2

    def _readers(self) -> dict:
        st = self.state
        now = self.clock.now()
        b = self.behaviour
        return {
            _POWER: lambda: bytes([st.power]),
            _VERSION: lambda: b"".join(
                (v[0] << 24 | v[1] << 16 | v[2]).to_bytes(4, "little") for v in b.firmware_version
            ),
            _FW_TAG: lambda: b.firmware_tag.encode("ascii") + b"\x00",
            _LED_CURRENT: lambda: bytes(st.led_current),
            _FREEZE: lambda: bytes([int(st.buffer_frozen)]),
            _INPUT: lambda: bytes([st.input_source]),
            _LED_ENABLE: lambda: bytes([st.led_enable]),
            _HW_STATUS: lambda: bytes([st.hardware_status]),
            _SYS_STATUS: lambda: bytes([st.system_status]),
            _MAIN_STATUS: self._main_status,
            _VALIDATE: self._read_validation,
            _DISPLAY_MODE: lambda: bytes([st.display_mode.get(now)]),
            _TRIG_OUT1: lambda: bytes(st.trig_out1),
            _TRIG_OUT2: lambda: bytes(st.trig_out2),
            _PAT_SOURCE: lambda: bytes([st.pattern_source]),
            _TRIG_MODE: lambda: bytes([st.trigger_mode]),
            _START_STOP: lambda: bytes([st.sequence.get(now)]),
            _EXPOSURE: lambda: (
                st.exposure_us.to_bytes(4, "little") + st.period_us.to_bytes(4, "little")
            ),
            _PAT_CONFIG: lambda: bytes(st.pattern_config),
            _MB_ADDRESS: lambda: bytes([st.mailbox_address]),
            _MB_CONTROL: lambda: bytes([st.mailbox]),
            _MB_DATA: self._read_mailbox,
        }

    def _writers(self) -> dict:
        return {
            _POWER: (1, self._w_power),
            _PARK: (1, self._w_park),
            _RESET: (None, lambda p: self.software_reset()),
            _LED_CURRENT: (3, lambda p: self._set_bytes("led_current", p)),
            _FREEZE: (1, self._w_freeze),
            _INPUT: (1, self._w_input),
            _LED_ENABLE: (1, self._w_led_enable),
            _VALIDATE: (1, self._w_validate),
            _DISPLAY_MODE: (1, self._w_display_mode),
            _TRIG_OUT1: (3, lambda p: self._set_bytes("trig_out1", p)),
            _TRIG_OUT2: (2, lambda p: self._set_bytes("trig_out2", p)),
            _PAT_SOURCE: (1, self._w_pattern_source),
            _TRIG_MODE: (1, self._w_trigger_mode),
            _START_STOP: (1, self._w_start_stop),
            _EXPOSURE: (8, self._w_exposure),
            _PAT_CONFIG: (4, self._w_pattern_config),
            _MB_ADDRESS: (1, self._w_mailbox_address),
            _MB_CONTROL: (1, self._w_mailbox_control),
            _MB_DATA: (None, self._w_mailbox_data),
        }

    # --- writers -------------------------------------------------------------------------

    def _set_bytes(self, name: str, payload: bytes) -> None:
        setattr(self.state, name, bytearray(payload))

    def _w_power(self, p: bytes) -> None:
        st = self.state
        if p[0] not in (0, 1):
            raise _Refuse
        if p[0] == 1 and st.power == 0:
            # Standby powers the DMD interface down: the sequence stops, mirrors park.
            st.sequence.set(0, self.clock.now(), 0.0)
            st.dmd_parked = True
        elif p[0] == 0 and st.power == 1:
            st.dmd_parked = False
            self._wake_until = self.clock.now() + self.behaviour.wake_s
        st.power = p[0]

    def _w_park(self, p: bytes) -> None:
        if p[0] not in (0, 1):
            raise _Refuse
        self.state.dmd_parked = bool(p[0])

    def _w_freeze(self, p: bytes) -> None:
        if p[0] not in (0, 1):
            raise _Refuse
        self.state.buffer_frozen = bool(p[0])

    def _w_input(self, p: bytes) -> None:
        if p[0] & 0x07 > 3 or (p[0] >> 3) & 0x07 > 5 or p[0] & 0xC0:
            raise _Refuse
        self.state.input_source = p[0]

    def _w_led_enable(self, p: bytes) -> None:
        if p[0] & 0xF0:
            raise _Refuse
        self.state.led_enable = p[0]

    def _w_display_mode(self, p: bytes) -> None:
        # The DLPC350 has only video (0) and pattern (1); 2 and 3 are DLPC900 modes.
        if p[0] > 1:
            raise _Refuse
        st = self.state
        if p[0] == 0:
            st.sequence.set(0, self.clock.now(), 0.0)
        st.display_mode.set(p[0], self.clock.now(), self.behaviour.state_latency_s)

    def _w_pattern_source(self, p: bytes) -> None:
        if p[0] not in (0, 3):
            raise _Refuse
        self.state.pattern_source = p[0]

    def _w_trigger_mode(self, p: bytes) -> None:
        if p[0] > 4:
            raise _Refuse
        self.state.trigger_mode = p[0]

    def _w_exposure(self, p: bytes) -> None:
        self.state.exposure_us = int.from_bytes(p[0:4], "little")
        self.state.period_us = int.from_bytes(p[4:8], "little")

    def _w_pattern_config(self, p: bytes) -> None:
        if p[0] & 0x80 or p[1] & 0xFE or p[3] & 0xC0:
            raise _Refuse
        self.state.pattern_config = bytearray(p)

    def _w_mailbox_control(self, p: bytes) -> None:
        if p[0] > 3:
            raise _Refuse
        self.state.mailbox = p[0]
        # Inference: opening a mailbox starts at offset 0 (TI always sets the address next).
        self.state.mailbox_address = 0

    def _w_mailbox_address(self, p: bytes) -> None:
        if p[0] > 127:
            raise _Refuse
        self.state.mailbox_address = p[0]

    def _w_mailbox_data(self, p: bytes) -> None:
        st = self.state
        if not p:
            raise _Refuse
        if st.mailbox == 2:  # pattern LUT, 3 bytes per entry
            if len(p) % 3 or st.mailbox_address + len(p) // 3 > rules.MAX_PATTERN_LUT_ENTRIES:
                raise _Refuse
            a = 3 * st.mailbox_address
            st.pattern_lut[a : a + len(p)] = p
            st.mailbox_address += len(p) // 3
        elif st.mailbox == 1:  # image-index LUT, 1 byte per entry
            if st.mailbox_address + len(p) > rules.MAX_IMAGE_LUT_ENTRIES:
                raise _Refuse
            st.image_lut[st.mailbox_address : st.mailbox_address + len(p)] = p
            st.mailbox_address += len(p)
        else:
            # Closed mailbox (inference: refused), or the variable-exposure LUT, whose data
            # go through 0x1A3E, which this emulator does not implement.
            raise _Refuse

    def _w_start_stop(self, p: bytes) -> None:
        st = self.state
        now = self.clock.now()
        action = p[0]
        if action > 2:
            raise _Refuse
        if action == 2:
            if st.display_mode.get(now) != 1:
                raise _Refuse
            if not self._validation_allows_start(now):
                raise _Refuse
        elif action == 1 and st.sequence.value != 2:
            raise _Refuse  # inference: only a running sequence can be paused
        st.sequence.set(action, now, self.behaviour.state_latency_s)

    def _w_validate(self, p: bytes) -> None:
        now = self.clock.now()
        self._validation_result = self.validation_bits()
        self._validation_done_at = now + self.behaviour.validation_busy_s
        self._validated_generation = self._config_generation

    # --- validation ------------------------------------------------------------------------

    def lut_words(self) -> list[LutWord]:
        """The configured pattern LUT entries (as many as 0x1A31 says), decoded."""
        st = self.state
        return [
            LutWord.from_bytes(bytes(st.pattern_lut[3 * k : 3 * k + 3]))
            for k in range(st.lut_entries)
        ]

    def validation_bits(self) -> int:
        """The 0x1A1A result bits (0–4) for the current configuration (see facts §2.4–2.5)."""
        st = self.state
        exp, per = st.exposure_us, st.period_us
        words = self.lut_words()
        bits = 0
        if exp == 0 or per == 0 or exp > per or per > rules.MAX_EXPOSURE_US:
            bits |= 0x01
        for w in words:
            if not 1 <= w.bit_depth <= 8 or not rules.pattern_number_allowed(
                w.pattern_number, w.bit_depth
            ):
                bits |= 0x02
            elif exp < rules.MIN_EXPOSURE_US[w.bit_depth]:
                bits |= 0x01
        if st.trigger_mode in (0, 4):
            # Inference: a VSYNC-triggered group longer than the input frame cannot be
            # shown, reported as an invalid exposure/period.
            budget = rules.vsync_budget_us(self.behaviour.video_rate_hz)
            starts = [k for k, w in enumerate(words) if w.trigger in (1, 2)] or [0]
            if starts[0] != 0:
                starts.insert(0, 0)
            for a, b in zip(starts, starts[1:] + [len(words)], strict=True):
                if (b - a) * per > budget:
                    bits |= 0x01
        if any(w.black_fill and w.trig_out_prev for w in words):
            bits |= 0x04
        if exp < per:
            for k, w in enumerate(words):
                if w.trigger not in (1, 2):
                    continue
                prev = (
                    words[k - 1] if k > 0 else (words[-1] if st.repeat and len(words) > 1 else None)
                )
                if prev is not None and not prev.black_fill:
                    bits |= 0x08
        if 0 < per - exp < rules.PERIOD_GAP_US:
            bits |= 0x10
        return bits

    def _read_validation(self) -> bytes:
        if self.clock.now() < self._validation_done_at:
            return bytes([0x80])
        return bytes([self._validation_result])

    def _validation_allows_start(self, now: float) -> bool:
        return (
            now >= self._validation_done_at
            and self._validated_generation == self._config_generation
            and not self._validation_result & 0x03
        )

    # --- reads -------------------------------------------------------------------------------

    def _main_status(self) -> bytes:
        st = self.state
        running = st.sequence.get(self.clock.now()) == 2
        return bytes(
            [
                int(st.dmd_parked)
                | int(running) << 1
                | int(st.buffer_frozen) << 2
                | int(st.gamma) << 3
            ]
        )

    def _read_mailbox(self) -> bytes:
        st = self.state
        if st.mailbox == 2:
            return bytes(st.pattern_lut[: 3 * st.lut_entries])
        if st.mailbox == 1:
            return bytes(st.image_lut[: st.image_lut_entries])
        raise _Refuse

    # --- what the mirrors do -----------------------------------------------------------------

    def mirror_states(
        self, frame: np.ndarray, entries: list[LutWord] | None = None
    ) -> list[MirrorState]:
        """The binary mirror images the DMD shows for one 24-bit video frame.

        frame: (1140, 912, 3) uint8, channels R, G, B as sent on the video port; entries:
        LUT entries (default: the configured LUT). 1-bit pattern numbers select bit planes
        0–7 = G0–G7, 8–15 = R0–R7, 16–23 = B0–B7; 24 is black, 25 white, 0x3F nothing (dark).
        Returns one :class:`MirrorState` per entry, in LUT order. Raises DmdParameterError
        for a frame of the wrong shape or type and DmdError for a LUT entry that is not 1-bit.
        """
        frame = np.asarray(frame)
        if frame.shape != (DMD_ROWS, DMD_COLUMNS, 3) or frame.dtype != np.uint8:
            raise DmdParameterError(
                f"a video-port frame must be ({DMD_ROWS}, {DMD_COLUMNS}, 3) uint8, got "
                f"{frame.shape} {frame.dtype}"
            )
        words = self.lut_words() if entries is None else list(entries)
        st = self.state
        out = []
        # Each colour channel the LUT uses is copied out of the interleaved frame once: reading
        # a (rows, cols) plane from an (rows, cols, 3) array strides over the other channels,
        # and 24 entries would do that 8 times per channel.
        channels: dict[int, np.ndarray] = {}
        for k, w in enumerate(words):
            if w.bit_depth != 1:
                raise DmdError(
                    f"LUT entry {k} has bit depth {w.bit_depth}; only 1-bit patterns are rendered"
                )
            if w.pattern_number < 24:
                ch = _CHANNEL_OF_GROUP[w.pattern_number // 8]
                if ch not in channels:
                    channels[ch] = np.ascontiguousarray(frame[:, :, ch])
                img = _bit_plane(channels[ch], w.pattern_number % 8)
            elif w.pattern_number == 25:
                img = np.ones((DMD_ROWS, DMD_COLUMNS), dtype=bool)
            else:
                img = np.zeros((DMD_ROWS, DMD_COLUMNS), dtype=bool)
            if w.invert:
                np.logical_not(img, out=img)  # img is this entry's own array
            out.append(MirrorState(k, img, st.exposure_us, st.period_us, w.leds, w.black_fill))
        return out

    def feed_video_frame(self, frame: np.ndarray) -> list[MirrorState]:
        """Present one video-port frame (at a VSYNC) and return what the mirrors show during
        this frame: the *previous* frame's patterns (one frame of latency, user's guide
        Fig. 4-4), and only while a VSYNC-triggered video-port sequence is running (else an
        empty list)."""
        frame = np.asarray(frame)
        if frame.shape != (DMD_ROWS, DMD_COLUMNS, 3) or frame.dtype != np.uint8:
            raise DmdParameterError(
                f"a video-port frame must be ({DMD_ROWS}, {DMD_COLUMNS}, 3) uint8, got "
                f"{frame.shape} {frame.dtype}"
            )
        with self._lock:
            st = self.state
            now = self.clock.now()
            playing = (
                st.display_mode.get(now) == 1
                and st.pattern_source == 0
                and st.trigger_mode == 0
                and st.sequence.get(now) == 2
            )
            previous = self._previous_frame
            # the same read-only array again cannot have changed; anything else is compared
            same = previous is not None and (
                (frame is self._last_input and not frame.flags.writeable) or _same_pixels(previous, frame))
            if not same:
                # a held frame keeps its copy (and its states). A read-only array that owns its
                # memory is kept as it is (the port's frames): it cannot change under us, the
                # trust the identity test above already places in read-only frames.
                owned = not frame.flags.writeable and frame.flags.owndata
                self._previous_frame = frame if owned else frame.copy()
            self._last_input = frame
            if not playing or previous is None:
                return []
            config = (tuple(self.lut_words()), st.exposure_us, st.period_us)
            shown = self._shown
            if shown is None or shown[0] is not previous or shown[1] != config:
                shown = self._shown = (previous, config, self.mirror_states(previous))
            return list(shown[2])
