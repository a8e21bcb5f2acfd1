"""Every registered DAQ driver implements the ABC and behaves the same through it."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
from collections.abc import Callable, Iterator

import numpy as np
import pytest

import angvel.drivers.daq
from angvel.drivers.daq import DaqDriver, DaqState, create_driver, driver_registry
from angvel.drivers.daq.errors import DaqDriverError, DaqRuntimeMissingError
from angvel.drivers.daq.serial_driver import SerialDaqDriver
from angvel.drivers.daq.sim.core import SimDaqCore
from angvel.drivers.daq.sim.pty import SimulatedSerialDaq
from angvel.drivers.daq.sim.usb import SimUsbBackend
from angvel.drivers.daq.usb_bulk import UsbBulkDaqDriver
from daq_conformance_checks import check_lifecycle

PUBLIC_API = ("open", "close", "configure", "start", "read", "stop", "reconnect")
HOOKS = ("_do_open", "_do_close", "_do_configure", "_do_start", "_do_read", "_do_stop")


pytestmark = pytest.mark.usefixtures("no_leaked_threads")


def test_registry_names_the_drivers():
    reg = driver_registry()
    assert set(reg) == {"serial", "usb-bulk", "nidaqmx", "sim-serial", "bench"}
    for name, cls in reg.items():
        assert cls.name == name
        assert issubclass(cls, DaqDriver) and not inspect.isabstract(cls), name
        assert (cls.__doc__ or "").strip(), name
        for hook in HOOKS:  # every hook is implemented somewhere below the ABC
            impl = next(k for k in cls.__mro__ if hook in vars(k))
            assert impl is not DaqDriver, f"{name} lacks {hook}"
        for method in PUBLIC_API:  # template methods are not overridden (sim-serial may extend close)
            if method != "close":
                assert getattr(cls, method) is getattr(DaqDriver, method), f"{name} overrides {method}"


def test_registry_is_built_not_mutated():
    a, b = driver_registry(), driver_registry()
    assert a == b and a is not b
    with pytest.raises(TypeError):
        a["fake"] = SerialDaqDriver  # type: ignore[index]
    assert "fake" not in driver_registry()


def test_create_driver_errors_name_the_problem():
    with pytest.raises(
        DaqDriverError, match="unknown DAQ driver 'labjack'; known: bench, nidaqmx, serial, sim-serial, usb-bulk"
    ):
        create_driver("labjack")
    with pytest.raises(DaqDriverError, match=r"takes no option\(s\) \['baud'\]"):
        create_driver("serial", url="/dev/ttyACM0", baud=9600)


def _public_items(module) -> Iterator[tuple[str, object]]:
    for name, obj in vars(module).items():
        if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
            continue
        if inspect.isclass(obj) or inspect.isfunction(obj):
            yield name, obj
            if inspect.isclass(obj):
                for attr, member in vars(obj).items():
                    if not attr.startswith("_") and (
                        inspect.isfunction(member) or isinstance(member, property)
                    ):
                        yield f"{name}.{attr}", member


def test_every_public_item_has_a_docstring():
    missing = []
    for info in pkgutil.walk_packages(angvel.drivers.daq.__path__, "angvel.drivers.daq."):
        module = importlib.import_module(info.name)
        assert (module.__doc__ or "").strip(), info.name
        for name, obj in _public_items(module):
            if not (inspect.getdoc(obj) or "").strip():
                missing.append(f"{info.name}.{name}")
    assert not missing


@pytest.fixture
def runnable(paper_scene) -> Iterator[Callable[[str], DaqDriver]]:
    """A driver of each runnable kind, connected to a simulated device; all closed after."""
    cleanup: list[Callable[[], None]] = []

    def make(name: str) -> DaqDriver:
        if name == "serial":
            dev = SimulatedSerialDaq(paper_scene, np.random.default_rng(0), paced=False)
            cleanup.append(dev.close)
            daq: DaqDriver = SerialDaqDriver(dev.port)
        elif name == "usb-bulk":
            core = SimDaqCore(paper_scene, np.random.default_rng(0), paced=False)
            daq = UsbBulkDaqDriver(backend=SimUsbBackend(core))
        else:
            daq = create_driver(name, paced=False)
        cleanup.append(daq.close)
        return daq

    yield make
    for fn in reversed(cleanup):
        fn()


@pytest.mark.parametrize("name", ["serial", "usb-bulk", "sim-serial", "bench"])
def test_lifecycle_contract(runnable, name):
    check_lifecycle(runnable(name))


def test_nidaqmx_contract_without_runtime():
    daq = create_driver("nidaqmx")
    with pytest.raises(DaqRuntimeMissingError):
        daq.open()
    assert daq.state == DaqState.CLOSED
