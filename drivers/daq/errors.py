"""Errors raised by the DAQ drivers, all rooted in :class:`angvel.instrument.errors.AngvelError`.

Two families matter to a caller:

- :class:`DaqLinkError` and its subclasses: the connection to the device is broken or does
  not speak our protocol (port missing or busy, disconnect, timeout, garbage). A driver that
  raises one of these moves to the ``failed`` state; :meth:`DaqDriver.reconnect` may help.
- everything else (:class:`DaqConfigError`, :class:`DaqCommandError`, :class:`DaqStateError`,
  ...): the request was wrong; the driver stays in the state it was in.

Every message names the port or device and the offending value.
"""

from __future__ import annotations

from angvel.instrument.errors import AngvelError, ParameterError


class DaqError(AngvelError):
    """Root of every DAQ error."""


class DaqStateError(DaqError):
    """A method was called in a state that does not allow it (e.g. ``read`` before ``start``)."""


class DaqConfigError(DaqError, ParameterError):
    """A configuration value (sample rate, input range, channel, sample format) that the
    device cannot do; the message names the value and what the device offers."""


class DaqDriverError(DaqError, ValueError):
    """An unknown driver name or bad driver options in a rig configuration."""


class DaqRuntimeMissingError(DaqError):
    """An optional package or vendor runtime the driver needs is not installed."""


class DaqCommandError(DaqError):
    """The device refused a command: it answered ``ERR <command> <reason>``."""

    def __init__(self, message: str, command: str = "", reason: str = "") -> None:
        super().__init__(message)
        self.command = command
        self.reason = reason


class DaqLinkError(DaqError):
    """The link to the device failed; the driver is now in the ``failed`` state."""


class DaqPortError(DaqLinkError):
    """The port cannot be opened: it does not exist, or permission is denied."""


class DaqPortBusyError(DaqPortError):
    """The port exists but another program (or another driver instance) holds it."""


class DaqDisconnectedError(DaqLinkError):
    """The device went away while open (cable pulled, device reset, pty closed)."""


class DaqTimeoutError(DaqLinkError):
    """The device did not answer a command within the timeout."""


class DaqProtocolError(DaqLinkError):
    """The device sent something that breaks the protocol (counter going back, wrong format)."""


class DaqIdentityError(DaqProtocolError):
    """The device on the port did not identify as a DAQ of our protocol (garbage or silence)."""


class DaqOverrunError(DaqLinkError):
    """The device's or the vendor driver's buffer overflowed and the run cannot go on."""
