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

from angvel.drivers.slm.base import SLMIdentity, SpatialLightModulator

__all__ = ["SLMIdentity", "SpatialLightModulator"]
