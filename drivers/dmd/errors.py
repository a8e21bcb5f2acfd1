"""Errors raised by the DMD package, all rooted in :class:`angvel.instrument.errors.AngvelError`.

Bad input (a forbidden exposure, a LUT the DLPC350 cannot play, a trajectory that leaves the
mirror array) is refused *before* anything is sent to a device, with the offending value in
the message. Failures on the wire keep their pyusb cause as ``__cause__`` and say which
command, endpoint and attempt failed.
"""

from __future__ import annotations

from angvel.instrument.errors import AngvelError, ParameterError
# Rendering a video is pattern design; its error is re-exported for the video builder.
from angvel.instrument.optics.errors import DmdPatternError, DmdVideoError  # noqa: F401


class DmdError(AngvelError):
    """Root of every DMD error."""


class DmdParameterError(DmdError, ParameterError):
    """A DMD setting is out of range or breaks one of the DLPC350's own rules
    (minimum exposure per bit depth, the 230 µs exposure gap, LUT size, VSYNC budget)."""


class DmdProtocolError(DmdError):
    """A report or reply does not follow the DLPC350 USB protocol (bad size, bad length field,
    message longer than 512 bytes, reply with the wrong length)."""


class DmdNackError(DmdProtocolError):
    """The device answered with the error (NACK) bit set.

    Attributes: opcode (the 16-bit command), name (its name, if known).
    """

    def __init__(self, message: str, opcode: int, name: str = "") -> None:
        super().__init__(message)
        self.opcode = opcode
        self.name = name


class DmdNotFoundError(DmdError):
    """No USB device with the requested vendor and product IDs is present."""


class DmdUsbError(DmdError):
    """A USB transfer or USB set-up step failed; ``__cause__`` is the pyusb error."""


class DmdTimeoutError(DmdUsbError):
    """A USB transfer timed out (after the configured retries)."""


class DmdDisconnectedError(DmdUsbError):
    """The device went away (unplugged, reset or rebooting)."""


class DmdValidationError(DmdError):
    """The device rejected the configured pattern sequence on validation (DLPC350: 0x1A1A).

    Attribute ``result``: the verdict, with ``ok``, ``errors`` and ``warnings`` — a
    :class:`angvel.drivers.dmd.base.ValidationReport` from ``DmdDevice.upload``, the decoded
    :class:`angvel.drivers.dmd.commands.ValidationResult` bits from the DLPC350 controller.
    """

    def __init__(self, message: str, result: object) -> None:
        super().__init__(message)
        self.result = result


class DmdStateError(DmdError):
    """The device or driver is not in the state an operation needs (not open, a read-back that
    never matches, a sequence that does not run after start)."""
