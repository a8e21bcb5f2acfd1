"""SLM devices: the driver ABC with ``_do_*`` hooks, the Qt driver for panels on a display
output, and a simulated SLM whose optics are computed.

Modules, one job each:

- :mod:`~angvel.drivers.slm.base` — the SLM driver ABC (``SpatialLightModulator``).
- :mod:`~angvel.drivers.slm.qt_slm` — ``QtSLM``: the panel as a pixel-exact full-screen window.
- :mod:`~angvel.drivers.slm.simulated` — ``SimulatedSLM``, whose optics are computed.
- :mod:`~angvel.drivers.slm.errors` — device errors (and the hologram-design errors re-exported).

What the SLM shows — holograms, encodings, LUTs, SLM specifications, the relay to the DMD — is
designed in :mod:`angvel.instrument.optics`. Importing this package imports only the base class.
See ``docs/slm.md``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from angvel.drivers.slm.base import SLMIdentity, SpatialLightModulator
from angvel.drivers.slm.errors import SlmError

__all__ = ["BUILTIN_KINDS", "SLMIdentity", "SLM_DRIVERS_GROUP", "SpatialLightModulator", "slm_registry"]

#: ``[slm] kind`` of the built-in SLMs: short name → "module:class or factory" (imported when
#: looked up): the simulated SLM of the virtual bench, the Qt SLM (a panel on a screen), and an
#: SLM angvel does not drive (no device).
BUILTIN_KINDS = {
    "simulated": "angvel.drivers.slm.simulated:SimulatedSLM",
    "qt": "angvel.drivers.slm.qt_slm:QtSLM",
    "external": "angvel.drivers.registry:external_device",
}
#: Entry-point group of third-party SLM drivers (subclasses of SpatialLightModulator).
SLM_DRIVERS_GROUP = "angvel.slm_drivers"


def slm_registry() -> Mapping[str, Any]:
    """``[slm] kind`` → SLM class or factory (read-only): the built-in kinds and the third-party
    ones of entry-point group ``angvel.slm_drivers`` (:class:`angvel.drivers.registry.DeviceRegistry`),
    imported when looked up. Raises SlmError for a third-party name that clashes with a built-in's."""
    from angvel.drivers.registry import DeviceRegistry

    return DeviceRegistry("SLM kind", BUILTIN_KINDS, SLM_DRIVERS_GROUP, SlmError)
