"""Errors of the live path, all rooted in :class:`angvel.instrument.errors.AngvelError`.

A consumer that falls behind the ring buffer is *not* an error: it gets an explicit
:class:`~angvel.instrument.acquire.ring.SampleRange` of what it lost. These exceptions are for
requests that cannot be carried out (a bad rig file, a call in the wrong state) and for
failures that stop a component (the disk is full, the DAQ is gone). :class:`RigConfigError`
(a bad rig file) is defined with the base errors, :mod:`angvel.instrument.errors`, since the
rig composition in :mod:`angvel.drivers` raises it too; it is named here for the live path.
"""

from __future__ import annotations

from angvel.instrument.errors import AngvelError, RigConfigError

__all__ = [
    "AcquireError",
    "RecorderError",
    "RecordingFormatError",
    "RecordingInUseError",
    "RigConfigError",
    "SessionError",
    "StateError",
]


class AcquireError(AngvelError):
    """Root of the errors raised by :mod:`angvel.instrument.acquire`."""


class StateError(AcquireError):
    """A call that the component's current state does not allow (e.g. ``start`` twice)."""


class RecorderError(AcquireError):
    """The recorder could not write (disk full, write error, file not creatable). The
    recorder stops; processing goes on; what was flushed before stays readable."""


class RecordingFormatError(AcquireError, ValueError):
    """A file is not an angvel recording, or not one this version can read."""


class RecordingInUseError(AcquireError):
    """A recording's writer flags cannot be cleared: a process still has the file open (or,
    where open files cannot be listed, it was modified moments ago)."""


class SessionError(AcquireError):
    """A live session cannot go on: the DAQ failed and could not be reconnected, the fit
    processes died, or a component did not stop in time."""
