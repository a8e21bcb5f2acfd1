"""angvel's measurement science and acquisition core (no Qt imports here).

Subpackages follow the data flow of ``DESIGN.md``: :mod:`angvel.instrument.sim` (the physics
simulator of paper Sec. 2), :mod:`angvel.instrument.signal` (burst detection and multi-Gaussian
fits, Sec. 4.1), :mod:`angvel.instrument.regress` (the Ω regressor, Sec. 4.2),
:mod:`angvel.instrument.acquire` (the live path) and :mod:`angvel.instrument.validate` (the DMD
validation runs of Sec. 3).
"""

__version__ = "0.1.0"
