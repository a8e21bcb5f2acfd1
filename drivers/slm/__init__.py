"""SLM: hologram generation (Arrizón amplitude encoding on a blazed carrier, paper ref. [26]),
SLM models as data, calibration LUTs, computed optics to the DMD, PNG output, the SLM driver
ABC and a simulated SLM.

Modules, one job each:

- :mod:`~angvel.drivers.slm.models` — SLM panel specifications (SDE1024, …) and :func:`slm_model`.
- :mod:`~angvel.drivers.slm.lut` — gray level ↔ phase calibration (:class:`PhaseLUT`).
- :mod:`~angvel.drivers.slm.fields` — LG modes, the ±l petal target, the input beam, overlaps.
- :mod:`~angvel.drivers.slm.encoding` — Arrizón-type phase encodings of a complex field.
- :mod:`~angvel.drivers.slm.carrier` — the blazed carrier grating.
- :mod:`~angvel.drivers.slm.hologram` — target → hologram gray levels, with input checks.
- :mod:`~angvel.drivers.slm.optics` — SLM → Fourier plane → iris → 4f image at the DMD.
- :mod:`~angvel.drivers.slm.png` — 8-bit grayscale PNG writer/reader (numpy + zlib + struct).
- :mod:`~angvel.drivers.slm.base` — the SLM driver ABC with ``_do_*`` hooks.
- :mod:`~angvel.drivers.slm.simulated` — :class:`SimulatedSLM`, whose optics are computed.
- :mod:`~angvel.drivers.slm.command` — :func:`hologram_command` for ``angvel hologram``.

See ``docs/slm.md`` for conventions and the measured checks.
"""

from angvel.drivers.slm.base import SLMIdentity, SpatialLightModulator
from angvel.drivers.slm.carrier import BlazedCarrier
from angvel.drivers.slm.command import hologram_command
from angvel.drivers.slm.encoding import (
    BesselJ0Encoding,
    BesselJ1Encoding,
    PhaseOnlyEncoding,
    SimpleEncoding,
    SincEncoding,
    encoding_for_stroke,
)
from angvel.drivers.slm.fields import InputBeam, lg_mode, overlap_fidelity, petal_field
from angvel.drivers.slm.hologram import Hologram, design_hologram, lg_hologram, petal_hologram
from angvel.drivers.slm.lut import PhaseLUT
from angvel.drivers.slm.models import SLM_MODELS, SLMModel, slm_model
from angvel.drivers.slm.optics import FirstOrderRelay, Iris, Telescope4f
from angvel.drivers.slm.png import read_hologram_png, write_hologram_png
from angvel.drivers.slm.simulated import SimulatedSLM

__all__ = [
    "SLM_MODELS",
    "BesselJ0Encoding",
    "BesselJ1Encoding",
    "BlazedCarrier",
    "FirstOrderRelay",
    "Hologram",
    "InputBeam",
    "Iris",
    "PhaseLUT",
    "PhaseOnlyEncoding",
    "SLMIdentity",
    "SLMModel",
    "SimpleEncoding",
    "SimulatedSLM",
    "SincEncoding",
    "SpatialLightModulator",
    "Telescope4f",
    "design_hologram",
    "encoding_for_stroke",
    "hologram_command",
    "lg_hologram",
    "lg_mode",
    "overlap_fidelity",
    "petal_field",
    "petal_hologram",
    "read_hologram_png",
    "slm_model",
    "write_hologram_png",
]
