"""What a validation run needs from a rig (data only).

A *rig* is the SLM, the DMD with its video port, and the DAQ behind the photodetector. The
validation (:mod:`angvel.instrument.validate.run`) talks to any rig through :class:`ValidationRig`;
the concrete rigs — the virtual bench and the hardware rig — are built from the one rig
configuration (:class:`angvel.instrument.acquire.rig.RigConfig`, the same file ``angvel measure``
and ``angvel daemon`` read; its ``[slm]``, ``[dmd]`` and ``[display]`` sections are the
validation's) by :func:`angvel.drivers.compose.build_rig`, so ``instrument`` never imports a
device class. :class:`ValidationRig`, :class:`AcquisitionSettings` and :class:`Recording` are
the rigs' base types (:mod:`angvel.drivers.bench.base`); :class:`RigConfig`, :func:`load_rig`,
:func:`rig_from_dict` and :class:`RigConfigError` are the rig loader's; all are named here for
the validation's callers.

On the virtual bench (``dmd.kind = "simulated"``) the light the validation measures exists only
in the simulation, so the DAQ that records it is always the bench's photodetector: ``[daq]``
with ``driver = "bench"`` sets its range, while a ``sim-serial`` ``[daq]`` (the live path's
simulated flow) leaves it at :data:`BENCH_RANGE_V` (:func:`validation_range_v`).
"""

from __future__ import annotations

from angvel.drivers.bench.base import AcquisitionSettings, Recording, ValidationRig
from angvel.instrument.acquire.rig import BENCH_DRIVER, RigConfig, load_rig, rig_from_dict
from angvel.instrument.errors import RigConfigError

__all__ = [
    "BENCH_RANGE_V",
    "LAB_FRAME_RATE_HZ",
    "SIMULATED_DEVICES_FRAME_RATE_HZ",
    "VIRTUAL_FRAME_RATE_HZ",
    "AcquisitionSettings",
    "Recording",
    "RigConfig",
    "RigConfigError",
    "ValidationRig",
    "check_validation_rig",
    "default_frame_rate_hz",
    "load_rig",
    "rig_from_dict",
    "validation_range_v",
]

#: Input range of the bench's photodetector DAQ in a validation on the virtual bench unless
#: ``[daq]`` is the bench DAQ itself, ±V.
BENCH_RANGE_V = 5.0


#: DMD frame rate of the virtual bench: one video frame per VSYNC of the 60 Hz video port, Hz.
VIRTUAL_FRAME_RATE_HZ = 60.0
#: DMD frame rate on a rig of simulated devices behind their real transports (``dmd.transport =
#: "emulated"``): three VSYNCs per frame, as its Qt video window's flips are not VSYNC-locked, Hz.
SIMULATED_DEVICES_FRAME_RATE_HZ = 20.0
#: The paper's DMD frame rate (Sec. 3.1), the default on a lab rig, Hz.
LAB_FRAME_RATE_HZ = 0.225


def default_frame_rate_hz(config: RigConfig) -> float:
    """The DMD frame rate a validation on ``config`` uses unless told otherwise, Hz: 60 on the
    virtual bench, 20 on a rig of simulated devices, the paper's 0.225 on a lab rig."""
    if config.is_virtual:
        return VIRTUAL_FRAME_RATE_HZ
    return SIMULATED_DEVICES_FRAME_RATE_HZ if config.simulated_devices else LAB_FRAME_RATE_HZ


def check_validation_rig(config: RigConfig) -> None:
    """Raise RigConfigError, naming the missing section, if ``config`` lacks a device a
    validation run drives (an SLM, a DMD, its video port): :meth:`RigConfig.require_validation`."""
    config.require_validation()


def validation_range_v(config: RigConfig) -> float:
    """The DAQ input range a validation on ``config`` records with, ±V (module docstring)."""
    if config.is_virtual and config.daq.driver != BENCH_DRIVER:
        return BENCH_RANGE_V
    return config.daq.range_v
