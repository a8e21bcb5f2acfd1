"""The DLP LightCrafter 4500 (DLPC350 controller) as a :class:`~angvel.drivers.dmd.base.DmdDevice`.

A thin adapter: the USB work is done by :class:`~angvel.drivers.dmd.usb_transport.Dlpc350UsbTransport`
and the command set by :class:`~angvel.drivers.dmd.controller.Dlpc350Controller`; this class only maps
the abstract device's hooks onto them, and decodes what the DLPC350 says (sequence state,
status registers, display mode, validation bits) into the base class's device-neutral
:class:`~angvel.drivers.dmd.base.PlaybackStatus` and
:class:`~angvel.drivers.dmd.base.ValidationReport`, and into :meth:`LightCrafter4500.diagnostics`
for people to read. Pass ``backend=SimulatedDlpc350Backend(...)`` to run the very same code
against the emulator.
"""

from __future__ import annotations

from typing import Any

from angvel.drivers.dmd import rules
from angvel.drivers.dmd.base import (
    DmdConstraints,
    DmdDevice,
    DmdIdentity,
    PlaybackState,
    PlaybackStatus,
    ValidationReport,
)
from angvel.drivers.dmd.clock import Clock, MonotonicClock
from angvel.drivers.dmd.commands import (
    DisplayMode,
    HardwareStatus,
    MainStatus,
    PowerMode,
    SequenceAction,
    ValidationResult,
)
from angvel.drivers.dmd.controller import ControllerTiming, Dlpc350Controller
from angvel.drivers.dmd.errors import DmdStateError
from angvel.drivers.dmd.sequence import PatternSequence
from angvel.drivers.dmd.usb_transport import Dlpc350UsbTransport, UsbSettings

#: What the LCr4500 can do from its video port.
LCR4500_CONSTRAINTS = DmdConstraints(
    columns=912,
    rows=1140,
    planes_per_frame=rules.PLANES_PER_BUFFER,
    video_rate_hz=rules.VIDEO_RATE_HZ,
    max_lut_entries=rules.MAX_PATTERN_LUT_ENTRIES,
    max_binary_rate_hz=rules.PLANES_PER_BUFFER * rules.VIDEO_RATE_HZ,
)

#: The model name the LCr4500 reports as.
LCR4500_MODEL = "DLP LightCrafter 4500 (DLPC350)"

#: The DLPC350's start/pause/stop command for each playback state.
_ACTIONS = {
    PlaybackState.PLAYING: SequenceAction.START,
    PlaybackState.PAUSED: SequenceAction.PAUSE,
    PlaybackState.STOPPED: SequenceAction.STOP,
}


def describe_main_status(main: MainStatus) -> str:
    """The main status register (0x1A0C) in words, e.g. "sequencer running, DMD parked"."""
    words = ["sequencer running" if main.sequencer_running else "sequencer stopped"]
    words += [w for on, w in ((main.dmd_parked, "DMD parked"), (main.buffer_frozen, "buffer frozen")) if on]
    return ", ".join(words)


def describe_hardware_status(hw: HardwareStatus) -> str:
    """The hardware status register (0x1A0A) in words: "healthy" or the faults it reports."""
    faults = [
        w
        for on, w in (
            (not hw.init_done, "initialisation not done"),
            (hw.dmd_reset_error, "DMD reset-controller error"),
            (hw.forced_swap_error, "forced swap error"),
            (hw.sequencer_abort, "sequencer abort"),
            (hw.sequencer_error, "sequencer error"),
        )
        if on
    ]
    return ", ".join(faults) or "healthy"


def decode_status(
    sequence: SequenceAction, main: MainStatus, hardware: HardwareStatus, mode: DisplayMode
) -> PlaybackStatus:
    """The DLPC350's read-backs as a device-neutral :class:`PlaybackStatus`.

    Playing needs both the start/stop read-back at START (what was commanded) and the main
    status's sequencer-running bit (what the sequencer does); healthy is the hardware status
    register's verdict.
    """
    if sequence == SequenceAction.START and main.sequencer_running:
        state = PlaybackState.PLAYING
    elif sequence == SequenceAction.PAUSE:
        state = PlaybackState.PAUSED
    else:
        state = PlaybackState.STOPPED
    detail = (
        f"DLPC350 sequence {sequence.name}, {mode.name.lower()} mode, {describe_main_status(main)}, "
        f"hardware {describe_hardware_status(hardware)}"
    )
    return PlaybackStatus(state, hardware.healthy, detail)


def validation_report(result: ValidationResult) -> ValidationReport:
    """The DLPC350's validation bits (0x1A1A) as a device-neutral :class:`ValidationReport`."""
    errors = result.errors + (("validation still busy",) if result.busy else ())
    return ValidationReport(result.ok, errors, result.warnings)


class LightCrafter4500(DmdDevice):
    """A DLP LightCrafter 4500 over USB.

    transport: an existing transport (else one is made from ``settings`` and ``backend``);
    backend: pyusb backend (None: libusb; the emulator's backend for tests); settings:
    :class:`UsbSettings`; clock: time source for all waits; timing: controller waits.
    The low-level command set is available as :attr:`controller` (for DLPC350 work; the
    rest of angvel uses only the :class:`~angvel.drivers.dmd.base.DmdDevice` interface).
    """

    def __init__(
        self,
        transport: Dlpc350UsbTransport | None = None,
        *,
        backend: Any = None,
        settings: UsbSettings | None = None,
        clock: Clock | None = None,
        timing: ControllerTiming | None = None,
    ) -> None:
        super().__init__()
        clock = clock if clock is not None else MonotonicClock()
        self.transport = (
            transport if transport is not None else Dlpc350UsbTransport(settings, backend, clock)
        )
        self.controller = Dlpc350Controller(self.transport, clock, timing)

    @property
    def constraints(self) -> DmdConstraints:
        """The LCr4500's constraints (912 × 1140, 24 planes at 60 Hz, 128 LUT entries)."""
        return LCR4500_CONSTRAINTS

    def _do_open(self) -> None:
        self.transport.open()
        try:
            if self.controller.power_mode() == PowerMode.STANDBY:
                self.controller.set_power_mode(PowerMode.NORMAL)
            hw = self.controller.hardware_status()
            if not hw.init_done:
                raise DmdStateError(f"the DLPC350 has not finished initialising: {hw}")
        except BaseException:
            self.transport.close()
            raise

    def _do_close(self) -> None:
        self.transport.close()

    def _do_configure(self, sequence: PatternSequence) -> None:
        self.controller.apply_sequence(sequence)

    def _do_validate(self) -> ValidationReport:
        return validation_report(self.controller.run_validation())

    def _do_playback(self, state: PlaybackState) -> None:
        self.controller.set_sequence(_ACTIONS[state])

    def _do_status(self) -> PlaybackStatus:
        c = self.controller
        return decode_status(c.sequence_state(), c.main_status(), c.hardware_status(), c.display_mode())

    def _do_identity(self) -> DmdIdentity:
        return DmdIdentity(LCR4500_MODEL, self.transport.description, self.controller.firmware_tag())

    def _do_diagnostics(self) -> dict[str, str]:
        c = self.controller
        return {
            "sequence": c.sequence_state().name.lower(),
            "display mode": c.display_mode().name.lower(),
            "main status": describe_main_status(c.main_status()),
            "hardware status": describe_hardware_status(c.hardware_status()),
        }
