"""The bench's own error: a device of the bench used in a state that does not allow it."""

from __future__ import annotations

from angvel.instrument.errors import AngvelError


class BenchError(AngvelError):
    """The bench is used in a state that does not allow it (no hologram shown, DMD not playing)."""
