"""The rig composition: the devices one rig file (:class:`angvel.instrument.acquire.rig.RigConfig`)
describes — the virtual bench, or the real SLM, LightCrafter 4500 and DAQ.

The live path (``angvel measure``, ``angvel daemon``, the lab window) needs only the rig's DAQ,
:func:`build_daq` (the DAQ registry's driver for ``[daq]``); a validation run (``angvel
validate``, the wizard) needs the whole rig, :func:`build_rig`, whose DAQ on real hardware is
that same driver.
"""

from __future__ import annotations

import logging

import numpy as np

from angvel.drivers.bench.hardware import HardwareRig
from angvel.drivers.bench.imperfections import BenchImperfections, BenchOptics
from angvel.drivers.bench.virtual import VirtualBench
from angvel.drivers.daq import create_driver
from angvel.drivers.daq.base import DaqDriver
from angvel.drivers.daq.errors import DaqError
from angvel.instrument.validate.rig import RigConfig, RigConfigError, check_validation_rig

log = logging.getLogger(__name__)


def build_daq(config: RigConfig) -> DaqDriver:
    """A new, closed DAQ driver for ``config``'s ``[daq]`` (what the live path acquires with:
    the DAQ registry's driver with :meth:`RigConfig.daq_options`). Raises RigConfigError naming
    ``daq.options`` if the driver refuses its options."""
    try:
        return create_driver(config.daq.driver, **config.daq_options())
    except DaqError as exc:
        raise RigConfigError(f"{config.source or 'rig'}: daq.options: {exc}") from exc


def build_rig(config: RigConfig, optics: BenchOptics | None = None) -> VirtualBench | HardwareRig:
    """The validation rig ``config`` describes, its devices open: the virtual bench when the
    DMD is simulated (``rig.imperfections``, ``rig.seed``, ``rig.clock``; ``optics``: its
    layout, default :class:`BenchOptics`), else the hardware rig. Raises RigConfigError naming
    the missing section for a rig without an SLM, DMD or video port, or ``daq.options`` for
    options the DAQ driver refuses."""
    check_validation_rig(config)
    slm, dmd, display = config.slm, config.dmd, config.display
    assert slm is not None and dmd is not None and display is not None  # checked above
    real_slm = None
    if slm.kind == "qt":
        from angvel.drivers.slm.qt_slm import QtSLM
        from angvel.instrument.optics.slm_models import slm_model

        real_slm = QtSLM(slm_model(slm.model), slm.screen, serial=slm.serial, settle_s=slm.settle_s)
    if config.is_virtual:
        if config.daq.driver != "bench":
            # the simulated mirrors send light only to the bench's own detector
            log.info("validation on the virtual bench records the bench's photodetector; "
                     "daq.driver = %r is the live path's DAQ", config.daq.driver)
        return VirtualBench(
            BenchImperfections.named(config.imperfections),
            optics,
            np.random.default_rng(config.seed),
            paced=config.clock == "paced",
            real_slm=real_slm,
        )
    from angvel.drivers.dmd.lightcrafter import LightCrafter4500
    from angvel.drivers.dmd.qt_video import QtVideoPort

    daq = build_daq(config)
    return HardwareRig(real_slm, LightCrafter4500(), QtVideoPort(display.screen), daq)
