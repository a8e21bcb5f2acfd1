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
Third-party drivers join by short name through entry-point group ``angvel.daq_drivers``
(docs/devices.md, "Third-party drivers").
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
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
    "BUILTIN_DRIVERS",
    "DAQ_DRIVERS_GROUP",
    "create_driver",
    "driver_registry",
]


#: The built-in DAQ drivers: short name → "module:class" (imported when looked up).
BUILTIN_DRIVERS = {
    "serial": "angvel.drivers.daq.serial_driver:SerialDaqDriver",
    "usb-bulk": "angvel.drivers.daq.usb_bulk:UsbBulkDaqDriver",
    "nidaqmx": "angvel.drivers.daq.nidaqmx_driver:NiDaqmxDriver",
    "sim-serial": "angvel.drivers.daq.sim.pty:SimSerialDaqDriver",
    "bench": "angvel.drivers.daq.sim.bench:BenchDaq",
}
#: Entry-point group of third-party DAQ drivers (subclasses of DaqDriver), by short name.
DAQ_DRIVERS_GROUP = "angvel.daq_drivers"


def driver_registry() -> Mapping[str, type[DaqDriver]]:
    """Short name → driver class (read-only): the built-in drivers (each class's ``name``) and
    the third-party ones of entry-point group ``angvel.daq_drivers``
    (:class:`angvel.drivers.registry.DeviceRegistry`). A driver's module is imported when its
    name is looked up, never on import of this package. Raises DaqDriverError for a
    third-party name that clashes with a built-in's."""
    from angvel.drivers.registry import DeviceRegistry

    return DeviceRegistry("DAQ driver", BUILTIN_DRIVERS, DAQ_DRIVERS_GROUP, DaqDriverError)


def create_driver(name: str, **options: Any) -> DaqDriver:
    """A new, closed driver for registry ``name`` with keyword ``options`` (from the rig config).

    Raises DaqDriverError naming an unknown driver (and listing the known ones) or options the
    driver does not take.
    """
    registry = driver_registry()
    if name not in registry:
        raise DaqDriverError(f"unknown DAQ driver {name!r}; known: {', '.join(sorted(registry))}")
    cls = registry[name]
    params = inspect.signature(cls.__init__).parameters
    unknown = sorted(set(options) - set(params) - {"self"})
    if unknown:
        accepted = ", ".join(p for p in params if p != "self")
        raise DaqDriverError(f"DAQ driver {name!r} takes no option(s) {unknown}; it takes: {accepted}")
    try:
        return cls(**options)
    except TypeError as exc:
        raise DaqDriverError(f"DAQ driver {name!r}: {exc}") from None
