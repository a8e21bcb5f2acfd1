"""The DLPC350's command set as Python methods over a message transport.

One method per command (``set_…`` writes, bare-noun methods read back), plus the waits and
read-back polls that TI's own host code uses: poll a display-mode or start/stop change until
the read-back matches, poll validation until its busy bit clears, wait after leaving standby.
The transport is anything with ``transact(message, retry_safe=...)`` — normally
:class:`~angvel.drivers.dmd.usb_transport.Dlpc350UsbTransport`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from angvel.instrument.checks import nonnegative_float, positive_float

from angvel.drivers.dmd import commands as c
from angvel.drivers.dmd.clock import Clock, MonotonicClock
from angvel.drivers.dmd.errors import (
    DmdParameterError,
    DmdProtocolError,
    DmdStateError,
    DmdTimeoutError,
    DmdValidationError,
)
from angvel.drivers.dmd.protocol import Message, Reply
from angvel.drivers.dmd.sequence import PatternSequence, check_exposure


class MessageTransport(Protocol):
    """What the controller needs from a transport."""

    def transact(self, message: Message, *, retry_safe: bool | None = None) -> Reply | None:
        """Send a message, return its reply (None if none was asked for)."""


@dataclass(frozen=True)
class ControllerTiming:
    """Waits used while configuring, s.

    step_s: between configuration steps (TI SDK: 10 ms); validate_first_poll_s: before the
    first validation poll (TI SDK: 100 ms); validate_poll_s: between polls (10 ms);
    validate_timeout_s: give up on a validation still busy after this long; state_poll_s /
    state_polls: interval and number of read-back polls after a display-mode or start/stop
    change (TI GUI: 100 ms, up to 10); wake_s: after leaving standby (≈ 2 s).
    Raises ParameterError for negative or non-finite values.
    """

    step_s: float = 0.01
    validate_first_poll_s: float = 0.1
    validate_poll_s: float = 0.01
    validate_timeout_s: float = 5.0
    state_poll_s: float = 0.1
    state_polls: int = 10
    wake_s: float = 2.0

    def __post_init__(self) -> None:
        for name in (
            "step_s",
            "validate_first_poll_s",
            "validate_poll_s",
            "state_poll_s",
            "wake_s",
        ):
            nonnegative_float(name, getattr(self, name))
        positive_float("validate_timeout_s", self.validate_timeout_s)
        if not isinstance(self.state_polls, int) or self.state_polls < 1:
            raise DmdParameterError(
                f"state_polls must be an integer >= 1, got {self.state_polls!r}"
            )


class Dlpc350Controller:
    """Typed access to every implemented DLPC350 command.

    transport: a :class:`MessageTransport`; clock: for the waits (share a
    :class:`~angvel.drivers.dmd.clock.ManualClock` with the emulator in tests); timing:
    :class:`ControllerTiming`. Methods raise what the transport raises (DmdTimeoutError,
    DmdDisconnectedError, DmdUsbError, DmdNackError) plus DmdProtocolError for a malformed
    reply and DmdStateError when a read-back never confirms a change.
    """

    def __init__(
        self,
        transport: MessageTransport,
        clock: Clock | None = None,
        timing: ControllerTiming | None = None,
    ) -> None:
        self.transport = transport
        self.clock = clock if clock is not None else MonotonicClock()
        self.timing = timing if timing is not None else ControllerTiming()

    # --- primitives ----------------------------------------------------------------------

    def write(self, command: c.Command, value: Any = None) -> None:
        """Send a write of ``command`` with ``value`` (acknowledged unless the command is
        not); raises DmdNackError if refused."""
        self.transport.transact(command.write(value), retry_safe=command.retry_safe)

    def read(self, command: c.Command) -> Any:
        """Read ``command`` back and decode the reply."""
        reply = self.transport.transact(command.read(), retry_safe=True)
        if reply is None:  # a read always asks for a reply; a transport that drops it is broken
            raise DmdProtocolError(f"read {command.name}: the transport returned no reply")
        return command.parse(reply.data)

    def _confirm(self, command: c.Command, expected: Any, resend: bool) -> None:
        """Poll the read-back of ``command`` until it equals ``expected``; with ``resend``
        the write is repeated before every poll (TI GUI does so for start/stop)."""
        seen = None
        for k in range(self.timing.state_polls):
            if resend and k > 0:
                self.write(command, expected)
            self.clock.sleep(self.timing.state_poll_s)
            seen = self.read(command)
            if seen == expected:
                return
        raise DmdStateError(
            f"{command.name} read back {seen!r} instead of {expected!r} after "
            f"{self.timing.state_polls} polls of {self.timing.state_poll_s} s"
        )

    # --- power, identity, status -----------------------------------------------------------

    def set_power_mode(self, mode: c.PowerMode) -> None:
        """Enter standby or normal operation; leaving standby waits ``wake_s`` and confirms
        by read-back."""
        mode = c.PowerMode(mode)
        try:
            self.write(c.POWER_CONTROL, mode)
        except DmdTimeoutError:
            # TI's GUI notes that the acknowledgement of this command may not come after a
            # wake from standby; the read-back below decides whether it worked.
            if mode != c.PowerMode.NORMAL:
                raise
        if mode == c.PowerMode.NORMAL:
            self.clock.sleep(self.timing.wake_s)
        self._confirm(c.POWER_CONTROL, mode, resend=False)

    def power_mode(self) -> c.PowerMode:
        """Current power mode."""
        return self.read(c.POWER_CONTROL)

    def version(self) -> c.Version:
        """Firmware and API versions (0x0205)."""
        return self.read(c.VERSION)

    def firmware_tag(self) -> str:
        """The firmware's ASCII tag (0x1AFF)."""
        return self.read(c.FIRMWARE_TAG)

    def hardware_status(self) -> c.HardwareStatus:
        """Hardware status bits (0x1A0A)."""
        return self.read(c.HARDWARE_STATUS)

    def system_status(self) -> c.SystemStatus:
        """System status bits (0x1A0B)."""
        return self.read(c.SYSTEM_STATUS)

    def main_status(self) -> c.MainStatus:
        """Main status bits (0x1A0C): parked, sequencer running, buffer frozen, gamma."""
        return self.read(c.MAIN_STATUS)

    def software_reset(self) -> None:
        """Reboot the controller (0x0802, no acknowledgement). The device drops off the bus:
        the transport must be closed and reopened after it has re-enumerated."""
        self.write(c.SOFTWARE_RESET)

    def park_dmd(self, park: bool) -> None:
        """Park (True) or unpark the micromirrors (0x0609)."""
        self.write(c.DMD_PARK, bool(park))

    def set_buffer_freeze(self, freeze: bool) -> None:
        """Stop (True) or allow frame-buffer swaps (0x100A)."""
        self.write(c.BUFFER_FREEZE, bool(freeze))

    def buffer_freeze(self) -> bool:
        """True while buffer swaps are frozen."""
        return self.read(c.BUFFER_FREEZE)

    # --- display configuration ------------------------------------------------------------

    def set_display_mode(self, mode: c.DisplayMode) -> None:
        """Video or pattern mode; polls the read-back until it matches."""
        mode = c.DisplayMode(mode)
        self.write(c.DISPLAY_MODE, mode)
        self._confirm(c.DISPLAY_MODE, mode, resend=False)

    def display_mode(self) -> c.DisplayMode:
        """Current display mode."""
        return self.read(c.DISPLAY_MODE)

    def set_input_source(self, setting: c.InputSourceSetting) -> None:
        """Video input source and port width (0x1A00)."""
        self.write(c.INPUT_SOURCE, setting)

    def input_source(self) -> c.InputSourceSetting:
        """Current video input source and port width."""
        return self.read(c.INPUT_SOURCE)

    def set_pattern_source(self, source: c.PatternSource) -> None:
        """Where pattern bit planes come from (0x1A22): the video port or flash."""
        self.write(c.PATTERN_SOURCE, source)

    def pattern_source(self) -> c.PatternSource:
        """Current pattern data source."""
        return self.read(c.PATTERN_SOURCE)

    def set_trigger_mode(self, mode: c.TriggerMode) -> None:
        """What advances the pattern sequence (0x1A23)."""
        self.write(c.TRIGGER_MODE, mode)

    def trigger_mode(self) -> c.TriggerMode:
        """Current pattern trigger mode."""
        return self.read(c.TRIGGER_MODE)

    def set_exposure_period(self, timing: c.ExposurePeriod, bit_depth: int | None = None) -> None:
        """Pattern exposure and frame period, µs (0x1A29).

        bit_depth: if given, the DLPC350's exposure rules for that depth are applied first
        (DmdParameterError before anything is sent); None sends the values as they are and
        leaves the verdict to the device's :meth:`validate`.
        """
        if bit_depth is not None:
            check_exposure(timing, bit_depth)
        self.write(c.EXPOSURE_FRAME_PERIOD, timing)

    def exposure_period(self) -> c.ExposurePeriod:
        """Current exposure and frame period, µs."""
        return self.read(c.EXPOSURE_FRAME_PERIOD)

    def set_pattern_config(self, config: c.PatternConfig) -> None:
        """LUT size, repeat, TRIG_OUT2 pattern count and image-LUT size (0x1A31)."""
        self.write(c.PATTERN_CONFIG, config)

    def pattern_config(self) -> c.PatternConfig:
        """Current pattern configuration."""
        return self.read(c.PATTERN_CONFIG)

    def set_led_enable(self, leds: c.LedEnable) -> None:
        """LED enables (0x1A07)."""
        self.write(c.LED_ENABLE, leds)

    def led_enable(self) -> c.LedEnable:
        """Current LED enables."""
        return self.read(c.LED_ENABLE)

    def set_led_current(self, current: c.LedCurrent) -> None:
        """LED PWM bytes as sent on the wire (0x0B01)."""
        self.write(c.LED_CURRENT, current)

    def led_current(self) -> c.LedCurrent:
        """Current LED PWM bytes."""
        return self.read(c.LED_CURRENT)

    def set_trig_out1(self, setting: c.TrigOut1) -> None:
        """TRIG_OUT1 polarity and delays (0x1A1D)."""
        self.write(c.TRIG_OUT1, setting)

    def trig_out1(self) -> c.TrigOut1:
        """Current TRIG_OUT1 setting."""
        return self.read(c.TRIG_OUT1)

    def set_trig_out2(self, setting: c.TrigOut2) -> None:
        """TRIG_OUT2 polarity and delay (0x1A1E)."""
        self.write(c.TRIG_OUT2, setting)

    def trig_out2(self) -> c.TrigOut2:
        """Current TRIG_OUT2 setting."""
        return self.read(c.TRIG_OUT2)

    # --- mailboxes and LUTs ---------------------------------------------------------------

    def open_mailbox(self, target: c.MailboxTarget) -> None:
        """Open a LUT for mailbox writes, or close the mailbox (0x1A33)."""
        self.write(c.MAILBOX_CONTROL, target)

    def mailbox(self) -> c.MailboxTarget:
        """Which LUT the mailbox is open on."""
        return self.read(c.MAILBOX_CONTROL)

    def set_mailbox_address(self, address: int) -> None:
        """Entry offset (0–127) in the open LUT for the next mailbox write (0x1A32)."""
        self.write(c.MAILBOX_ADDRESS, address)

    def mailbox_address(self) -> int:
        """Current mailbox offset."""
        return self.read(c.MAILBOX_ADDRESS)

    def write_mailbox(self, data: bytes) -> None:
        """Raw mailbox data (0x1A34) at the current address of the open LUT."""
        self.write(c.MAILBOX_DATA, bytes(data))

    def write_pattern_lut(
        self, entries: tuple[c.PatternLutEntry, ...] | list[c.PatternLutEntry]
    ) -> None:
        """Write the whole pattern LUT from entry 0 in one message, as TI's host code does,
        then close the mailbox."""
        data = c.encode_pattern_lut(tuple(entries))
        self.open_mailbox(c.MailboxTarget.PATTERN_LUT)
        self.set_mailbox_address(0)
        self.write_mailbox(data)
        self.open_mailbox(c.MailboxTarget.CLOSED)

    def pattern_lut(self) -> tuple[c.PatternLutEntry, ...]:
        """Read back the configured pattern LUT entries (as many as 0x1A31 says)."""
        self.open_mailbox(c.MailboxTarget.PATTERN_LUT)
        self.set_mailbox_address(0)
        data = self.read(c.MAILBOX_DATA)
        self.open_mailbox(c.MailboxTarget.CLOSED)
        return c.decode_pattern_lut(data)

    # --- validation and playback ------------------------------------------------------------

    def start_validation(self) -> None:
        """Ask the device to check the configured sequence (0x1A1A write)."""
        self.write(c.VALIDATE)

    def validation_result(self) -> c.ValidationResult:
        """The validation read-back (busy bit and result bits)."""
        return self.read(c.VALIDATE)

    def run_validation(self) -> c.ValidationResult:
        """Start validation and poll until the busy bit clears; return the decoded result
        without judging it. Raises DmdStateError if still busy after validate_timeout_s."""
        t = self.timing
        self.start_validation()
        self.clock.sleep(t.validate_first_poll_s)
        deadline = self.clock.now() + t.validate_timeout_s
        while True:
            result = self.validation_result()
            if not result.busy:
                return result
            if self.clock.now() >= deadline:
                raise DmdStateError(
                    f"validation (0x1A1A) still busy after {t.validate_timeout_s} s"
                )
            self.clock.sleep(t.validate_poll_s)

    def validate(self) -> c.ValidationResult:
        """Validate and raise DmdValidationError (with the decoded result) if the device
        found an error (bits 0 or 1); warnings are returned in the result."""
        result = self.run_validation()
        if not result.ok:
            ep = self.exposure_period()
            raise DmdValidationError(
                "the DLPC350 rejected the pattern sequence: "
                + "; ".join(result.errors)
                + (f" (warnings: {'; '.join(result.warnings)})" if result.warnings else "")
                + f" — exposure {ep.exposure_us} µs, frame period {ep.period_us} µs",
                result,
            )
        return result

    def set_sequence(self, action: c.SequenceAction) -> None:
        """Start, pause or stop the pattern sequence, re-sending until the read-back
        matches (as TI's GUI does)."""
        action = c.SequenceAction(action)
        self.write(c.SEQUENCE_START_STOP, action)
        self._confirm(c.SEQUENCE_START_STOP, action, resend=True)

    def sequence_state(self) -> c.SequenceAction:
        """Current sequence state (STOP, PAUSE or START = running)."""
        return self.read(c.SEQUENCE_START_STOP)

    def apply_sequence(self, sequence: PatternSequence, *, check: bool = True) -> None:
        """Put the device in pattern mode and configure ``sequence`` (not yet validated or
        started): stop, video input, pattern mode, source, trigger, timing, pattern
        configuration, LUT.

        check: apply the host-side rules first (DmdParameterError before anything is sent);
        False sends the sequence as it is, so that the device's own validation judges it.
        """
        if check:
            sequence.check()
        config = sequence.config
        steps = (
            lambda: self.set_sequence(c.SequenceAction.STOP),
            # The video input must be the parallel (HDMI) port at 24 bits so that every
            # bit of a 24-bit frame reaches the bit planes unchanged.
            lambda: self.set_input_source(
                c.InputSourceSetting(c.InputSource.PARALLEL, c.PortWidth.BITS_24)
            ),
            lambda: self.set_display_mode(c.DisplayMode.PATTERN),
            lambda: self.set_pattern_source(sequence.source),
            lambda: self.set_trigger_mode(sequence.trigger_mode),
            lambda: self.set_exposure_period(sequence.timing),
            lambda: self.set_pattern_config(config),
            lambda: self.write_pattern_lut(sequence.entries),
        )
        for step in steps:
            step()
            self.clock.sleep(self.timing.step_s)
