"""DAQ drivers: one abstract base (:class:`~angvel.drivers.daq.base.DaqDriver`), real drivers and
simulated devices, picked by a short name from a rig configuration.

    >>> from angvel.drivers.daq import create_driver
    >>> daq = create_driver("sim-serial", seed=1, paced=False)

Names: "serial" (our protocol over pyserial), "usb-bulk" (the same frames over a vendor-class
USB bulk endpoint, pyusb), "nidaqmx" (NI-DAQmx, optional extra ``ni``), "sim-serial" (the
serial driver with its own simulated device on a pty), "bench" (the bench DAQ,
:class:`angvel.drivers.daq.sim.bench.BenchDaq`: made here it samples a dark photodetector of its
own, so it records the detector's dark level and noise; the rig composition,
:func:`angvel.drivers.compose.build_rig`, makes the one that samples a virtual bench's mirrors).
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

from angvel.drivers.daq.base import DaqBlock, DaqConfig, DaqConstraints, DaqDriver, DaqIdentity, DaqState, LostRange
from angvel.drivers.daq.errors import DaqDriverError

__all__ = [
    "DaqBlock",
    "DaqConfig",
    "DaqConstraints",
    "DaqDriver",
    "DaqIdentity",
    "DaqState",
    "LostRange",
    "create_driver",
    "driver_registry",
]


def driver_registry() -> Mapping[str, type[DaqDriver]]:
    """Short name → driver class, built from the classes' ``name`` attributes (read-only).
    The drivers are imported here, when asked for, never on import of this package."""
    from angvel.drivers.daq.nidaqmx_driver import NiDaqmxDriver
    from angvel.drivers.daq.serial_driver import SerialDaqDriver
    from angvel.drivers.daq.sim.bench import BenchDaq
    from angvel.drivers.daq.sim.pty import SimSerialDaqDriver
    from angvel.drivers.daq.usb_bulk import UsbBulkDaqDriver

    classes: tuple[type[DaqDriver], ...] = (
        SerialDaqDriver,
        UsbBulkDaqDriver,
        NiDaqmxDriver,
        SimSerialDaqDriver,
        BenchDaq,
    )
    return MappingProxyType({cls.name: cls for cls in classes})


def create_driver(name: str, **options: Any) -> DaqDriver:
    """A new, closed driver for registry ``name`` with keyword ``options`` (from the rig config).

    Raises DaqDriverError naming an unknown driver (and listing the known ones) or options the
    driver does not take.
    """
    registry = driver_registry()
    try:
        cls = registry[name]
    except KeyError:
        raise DaqDriverError(f"unknown DAQ driver {name!r}; known: {', '.join(sorted(registry))}") from None
    params = inspect.signature(cls.__init__).parameters
    unknown = sorted(set(options) - set(params) - {"self"})
    if unknown:
        accepted = ", ".join(p for p in params if p != "self")
        raise DaqDriverError(f"DAQ driver {name!r} takes no option(s) {unknown}; it takes: {accepted}")
    try:
        return cls(**options)
    except TypeError as exc:
        raise DaqDriverError(f"DAQ driver {name!r}: {exc}") from None
