"""The device registries (angvel.drivers.registry): one per device kind, built-in names and
third-party drivers through entry points (a fake distribution on sys.path under tmp_path)."""

from __future__ import annotations

import logging
import sys
import textwrap
from pathlib import Path

import pytest

from angvel.drivers.daq import BUILTIN_DRIVERS, create_driver, driver_registry
from angvel.drivers.daq.base import DaqDriver
from angvel.drivers.daq.errors import DaqDriverError
from angvel.drivers.dmd import display_registry, dmd_registry
from angvel.drivers.dmd.errors import DmdError
from angvel.drivers.slm import slm_registry
from angvel.drivers.slm.errors import SlmError
from angvel.instrument.acquire.rig import DISPLAY_KINDS, DMD_KINDS, SLM_KINDS, rig_from_dict
from angvel.instrument.errors import RigConfigError

REGISTRIES = {
    "daq": (driver_registry, tuple(BUILTIN_DRIVERS), DaqDriverError),
    "slm": (slm_registry, SLM_KINDS, SlmError),
    "dmd": (dmd_registry, DMD_KINDS, DmdError),
    "display": (display_registry, DISPLAY_KINDS, DmdError),
}

#: A third-party DAQ driver: the sim-serial driver under another name.
PLUGIN_MODULE = '''
from angvel.drivers.daq.sim.pty import SimSerialDaqDriver


class AcmeDaq(SimSerialDaqDriver):
    name = "acme"
'''


def _distribution(root: Path, entry_points: str, module: str = "", mod_name: str = "acme_daq") -> Path:
    """A fake installed distribution under ``root`` (a ``*.dist-info`` with ``entry_points.txt``)."""
    info = root / "acme_daq-1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: acme-daq\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(textwrap.dedent(entry_points))
    if module:
        (root / f"{mod_name}.py").write_text(module)
    return root


@pytest.fixture
def on_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """Put a fake distribution on sys.path (removed, with its module, after the test)."""

    def install(entry_points: str, module: str = "") -> None:
        root = _distribution(tmp_path / "site", entry_points, module)
        monkeypatch.syspath_prepend(str(root))

    yield install
    sys.modules.pop("acme_daq", None)


@pytest.mark.parametrize("kind", sorted(REGISTRIES))
def test_every_builtin_name_resolves(kind: str) -> None:
    registry_of, names, _ = REGISTRIES[kind]
    registry = registry_of()
    assert tuple(registry)[: len(names)] == names
    for name in names:
        assert registry.is_builtin(name)
        assert registry[name] is not None and registry.lookup(name) is registry[name]


def test_builtin_daq_drivers_are_named_as_registered() -> None:
    registry = driver_registry()
    for name in BUILTIN_DRIVERS:
        assert registry[name].name == name and issubclass(registry[name], DaqDriver)


def test_registry_is_read_only_and_lazy() -> None:
    registry = slm_registry()
    with pytest.raises(TypeError):
        registry["x"] = object()  # type: ignore[index]
    assert "qt" in registry and "nope" not in registry


@pytest.mark.parametrize("kind", sorted(REGISTRIES))
def test_an_unknown_name_errors_naming_the_known_ones(kind: str) -> None:
    registry_of, names, error = REGISTRIES[kind]
    with pytest.raises(error, match="unknown .*'nope'; known: ") as info:
        registry_of().lookup("nope")
    assert all(name in str(info.value) for name in names)


def test_unknown_kind_in_a_rig_file_names_the_key_and_the_known_ones() -> None:
    with pytest.raises(RigConfigError, match=r"slm\.kind: must be one of simulated, qt, external, got 'holo'"):
        rig_from_dict({"dmd": {"kind": "simulated"}, "slm": {"kind": "holo"}})
    with pytest.raises(DaqDriverError, match="unknown DAQ driver 'nope'; known: bench, nidaqmx"):
        create_driver("nope")


def test_a_third_party_daq_driver_is_found_by_its_short_name(on_path) -> None:
    on_path("[angvel.daq_drivers]\nacme = acme_daq:AcmeDaq\n", PLUGIN_MODULE)
    registry = driver_registry()
    assert "acme" in registry and not registry.is_builtin("acme")
    assert "acme-daq" in registry.origin("acme")
    rig = rig_from_dict({"daq": {"driver": "acme", "options": {"seed": 3, "paced": False}}})
    assert rig.daq.driver == "acme" and rig.daq.options == {"seed": 3, "paced": False}
    daq = create_driver("acme", seed=3, paced=False)
    assert type(daq).__name__ == "AcmeDaq"
    with pytest.raises(RigConfigError, match="daq.options.colour: DAQ driver 'acme' has no option 'colour'"):
        rig_from_dict({"daq": {"driver": "acme", "options": {"colour": 1}}})


def test_a_broken_entry_point_logs_one_line_and_the_builtins_still_work(on_path, caplog) -> None:
    on_path("[angvel.daq_drivers]\nbroken = acme_missing_module:Nothing\n")
    with caplog.at_level(logging.WARNING, logger="angvel.drivers.registry"):
        registry = driver_registry()
        driver_registry()  # asked again: not reported again
        create_driver("sim-serial", paced=False)
    lines = [r for r in caplog.records if "broken" in r.getMessage()]
    assert len(lines) == 1 and "failed to load" in lines[0].getMessage()
    assert "broken" not in registry and "serial" in registry
    rig = rig_from_dict({"daq": {"driver": "serial", "options": {"url": "loop://"}}})
    assert rig.daq.driver == "serial"


def test_a_name_clash_with_a_builtin_is_refused_naming_both(on_path) -> None:
    on_path("[angvel.daq_drivers]\nserial = acme_daq:AcmeDaq\n[angvel.slm_drivers]\nqt = acme_daq:AcmeDaq\n",
            PLUGIN_MODULE)
    with pytest.raises(DaqDriverError, match=r"'serial' of entry point .*acme-daq.* clashes with the built-in "
                                             r"DAQ driver 'serial' \(angvel\.drivers\.daq\.serial_driver:SerialDaqDriver\)"):
        driver_registry()
    with pytest.raises(SlmError, match="clashes with the built-in SLM kind 'qt'"):
        slm_registry()
    with pytest.raises(RigConfigError, match=r"daq\.driver: .*clashes with the built-in"):
        rig_from_dict({"daq": {"driver": "serial"}})
