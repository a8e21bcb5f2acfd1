"""angvel's measurement science and acquisition core (no Qt imports here).

Subpackages follow the data flow of ``DESIGN.md``: :mod:`instrument.sim` (the physics
simulator of paper Sec. 2), :mod:`instrument.signal` (burst detection and multi-Gaussian
fits, Sec. 4.1), :mod:`instrument.regress` (the Ω regressor, Sec. 4.2),
:mod:`instrument.acquire` (the live path) and :mod:`instrument.validate` (the DMD
validation runs of Sec. 3).
"""

__version__ = "0.1.0"
