"""Errors raised by the SLM devices, all rooted in :class:`angvel.instrument.errors.AngvelError`.

Device state errors are here; the hologram-design errors (bad parameters, an unknown SLM model,
a carrier that does not separate the orders, a frame of the wrong shape) are those of
:mod:`angvel.instrument.optics.errors`, re-exported so that driver code raises them by one name.
"""

from __future__ import annotations

from angvel.instrument.errors import AngvelError
from angvel.instrument.optics.errors import (
    CarrierError,
    HologramFormatError,
    PhaseStrokeError,
    RelayError,
    SlmParameterError,
    UnknownSlmModelError,
)

__all__ = [
    "CarrierError",
    "HologramFormatError",
    "PhaseStrokeError",
    "RelayError",
    "SlmError",
    "SlmParameterError",
    "SlmStateError",
    "UnknownSlmModelError",
]


class SlmError(AngvelError):
    """Root of every SLM device error."""


class SlmStateError(SlmError):
    """The device is not in the state an operation needs (e.g. ``show`` before ``open``, no
    hologram shown yet)."""
