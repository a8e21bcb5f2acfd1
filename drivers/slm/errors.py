"""Errors raised by the SLM package, all rooted in :class:`angvel.instrument.errors.AngvelError`.

Bad input (a zero waist, a non-integer l, an unknown SLM model, a carrier grating that does not
separate the diffraction orders, a frame of the wrong shape) is refused before any hologram is
computed or shown, with the offending value in the message.
"""

from __future__ import annotations

from angvel.instrument.errors import AngvelError, ParameterError


class SlmError(AngvelError):
    """Root of every SLM error."""


class SlmParameterError(SlmError, ParameterError):
    """A hologram or SLM parameter is out of range, of the wrong type, or not finite."""


class UnknownSlmModelError(SlmParameterError):
    """The SLM model name is not in the table of :mod:`angvel.drivers.slm.models`; the message lists
    the known names."""


class CarrierError(SlmParameterError):
    """The blazed carrier grating is unusable: period below 2 SLM pixels, a first order that
    crosses the Nyquist limit, or a spatial filter around the +1 order that cannot pass the
    target's spectrum (the orders are not separated for the target's bandwidth)."""


class PhaseStrokeError(SlmParameterError):
    """An encoding needs a larger phase range than the SLM's calibration lookup table spans."""


class HologramFormatError(SlmParameterError):
    """A frame or hologram array has the wrong shape, dtype or gray-level range for the SLM."""


class SlmStateError(SlmError):
    """The device is not in the state an operation needs (e.g. ``show`` before ``open``, no
    hologram shown yet, no light through the spatial filter)."""
