"""The project's exception hierarchy, rooted in :class:`AngvelError`.

Every error raised on bad input is one of these, and its message names the offending
field and value. A burst that cannot be analysed is *not* an exception: it is a rejected
result carrying a reason.
"""

from __future__ import annotations


class AngvelError(Exception):
    """Root of every error angvel raises on purpose."""


class ParameterError(AngvelError, ValueError):
    """A parameter is out of its allowed range, of the wrong type, or not finite."""


class RigConfigError(ParameterError):
    """A rig file or table is malformed, or names devices that cannot be built or work
    together; the message names the key (``daq.driver``, ``daq.options``, ``[dmd]``, ...) and
    the offending value. Here, beside the root, because the rig loader
    (:mod:`angvel.instrument.acquire.rig`) and the rig composition (:mod:`angvel.drivers.compose`)
    both raise it."""


class SceneError(AngvelError, ValueError):
    """A scene file or scene dictionary is malformed (unknown key, bad value, bad type)."""


class TrajectoryError(AngvelError, ValueError):
    """A trajectory cannot be simulated (never on the grid, too many samples, ...)."""
