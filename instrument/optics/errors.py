"""Errors of hologram and pattern design, all rooted in :class:`angvel.instrument.errors.AngvelError`.

Bad input (a zero waist, a non-integer l, an unknown SLM model, a carrier grating that does not
separate the diffraction orders, a disc that leaves the mirror array) is refused before anything
is computed, with the offending value in the message. Device errors (a frame shown before
``open``, a USB failure) are the drivers' own (:mod:`angvel.drivers.slm.errors`,
:mod:`angvel.drivers.dmd.errors`).
"""

from __future__ import annotations

from angvel.instrument.errors import AngvelError, ParameterError, TrajectoryError


class OpticsError(AngvelError):
    """Root of every hologram- and pattern-design error."""


class SlmParameterError(OpticsError, ParameterError):
    """A hologram or SLM parameter is out of range, of the wrong type, or not finite."""


class UnknownSlmModelError(SlmParameterError):
    """The SLM model name is not in the table of :mod:`angvel.instrument.optics.slm_models`; the
    message lists the known names."""


class CarrierError(SlmParameterError):
    """The blazed carrier grating is unusable: period below 2 SLM pixels, a first order that
    crosses the Nyquist limit, or a spatial filter around the +1 order that cannot pass the
    target's spectrum (the orders are not separated for the target's bandwidth)."""


class PhaseStrokeError(SlmParameterError):
    """An encoding needs a larger phase range than the SLM's calibration lookup table spans."""


class HologramFormatError(SlmParameterError):
    """A frame or hologram array has the wrong shape, dtype or gray-level range for the SLM."""


class RelayError(OpticsError):
    """The computed SLM → DMD relay cannot image the beam (e.g. no light through the iris)."""


class DmdPatternError(OpticsError, ParameterError):
    """A DMD mirror-array geometry or rendering setting is out of range or of the wrong type."""


class DmdVideoError(OpticsError, TrajectoryError):
    """A DMD video cannot be rendered: the disc leaves the mirror array, the transit has
    too few samples, or the video would be too long."""
