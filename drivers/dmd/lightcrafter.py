"""The DLP LightCrafter 4500 (DLPC350 controller) as a :class:`~angvel.drivers.dmd.base.DmdDevice`.

A thin adapter: the USB work is done by :class:`~angvel.drivers.dmd.usb_transport.Dlpc350UsbTransport`
and the command set by :class:`~angvel.drivers.dmd.controller.Dlpc350Controller`; this class only maps
the abstract device's hooks onto them. Pass ``backend=SimulatedDlpc350Backend(...)`` to run the
very same code against the emulator.
"""

from __future__ import annotations

from typing import Any

from angvel.drivers.dmd import rules
from angvel.drivers.dmd.base import DmdConstraints, DmdDevice, PlaybackStatus
from angvel.drivers.dmd.clock import Clock, MonotonicClock
from angvel.drivers.dmd.commands import PowerMode, SequenceAction, ValidationResult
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


class LightCrafter4500(DmdDevice):
    """A DLP LightCrafter 4500 over USB.

    transport: an existing transport (else one is made from ``settings`` and ``backend``);
    backend: pyusb backend (None: libusb; the emulator's backend for tests); settings:
    :class:`UsbSettings`; clock: time source for all waits; timing: controller waits.
    The low-level command set is available as :attr:`controller`.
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

    def _do_validate(self) -> ValidationResult:
        return self.controller.run_validation()

    def _do_sequence(self, action: SequenceAction) -> None:
        self.controller.set_sequence(action)

    def _do_status(self) -> PlaybackStatus:
        c = self.controller
        return PlaybackStatus(
            c.sequence_state(), c.main_status(), c.hardware_status(), c.display_mode()
        )
