"""Opt-in hardware tests: ``pytest --hardware RIG.toml tests/test_hardware.py`` runs the driver
conformance checks against the devices the rig file names; without ``--hardware`` every test
here is skipped (the ``hardware_rig`` fixture of conftest.py).

What is read from the rig file (docs/devices.md):

* ``[daq]``: through the rig loader (``load_rig`` of :mod:`angvel.instrument.acquire.rig`) and the
  rig composition (``build_rig`` of :mod:`angvel.drivers.compose`) — the driver, its options,
  rate, range and channel; the DAQ lifecycle checks of tests/test_daq_conformance.py run on it.
* ``[dmd]``: ``kind = "lightcrafter"`` (the LightCrafter 4500 over USB) or ``"simulated"`` (the
  same driver on the simulated DLPC350): open, identity, status, close.
* ``[slm]``: ``kind = "qt"`` with ``model`` and ``screen`` (and optional ``serial``,
  ``settle_s``): a petal hologram is shown on the panel's screen and read back bit for bit.

``[slm]`` and ``[dmd]`` are taken from the loader's sections when it has them, else read from
the file's tables (and ``[daq]`` is then validated alone).

A test whose table is absent (or of a kind it cannot drive) is skipped with the reason.
"""

from __future__ import annotations

import tomllib
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from daq_conformance_checks import check_lifecycle

from angvel.drivers.compose import build_rig
from angvel.instrument.acquire.rig import RigConfig, load_rig, rig_from_dict

#: The sections every version of the rig loader knows.
ACQUIRE_SECTIONS = {"rig", "daq", "analysis", "processing", "recording"}
#: True when the rig loader knows ``[slm]`` and ``[dmd]`` (else their tables are read from the
#: file and ``[daq]`` is validated alone).
LOADER_HAS_DEVICES = {"slm", "dmd"} <= {f.name for f in fields(RigConfig)}


def _tables(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        pytest.fail(f"rig file {str(path)!r} is not valid TOML: {exc}", pytrace=False)


def _rig(path: Path) -> tuple[RigConfig, dict[str, Any]]:
    """The rig as the loader validates it, and the file's tables."""
    data = _tables(path)
    if LOADER_HAS_DEVICES or set(data) <= ACQUIRE_SECTIONS:
        return load_rig(path), data
    daq_only = {"daq": data["daq"]} if "daq" in data else {}
    return rig_from_dict(daq_only, where=f"rig file {str(path)!r}", base_dir=path.parent, source=str(path)), data


def _device_table(path: Path, name: str) -> dict[str, Any]:
    """The ``[slm]`` or ``[dmd]`` settings: the loader's section when it has one, else the
    file's table; skips the test when the rig has neither."""
    rig, data = _rig(path)
    section = getattr(rig, name, None)
    if section is not None:
        return asdict(section)
    t = data.get(name)
    if t is None:
        pytest.skip(f"the rig file {path.name} has no [{name}] table")
    if not isinstance(t, dict):
        pytest.fail(f"rig file {str(path)!r}: [{name}] must be a table, got {t!r}", pytrace=False)
    return t


@pytest.mark.usefixtures("no_leaked_threads")
def test_daq_conformance(hardware_rig: Path) -> None:
    rig, data = _rig(hardware_rig)
    if "daq" not in data:
        pytest.skip(f"the rig file {hardware_rig.name} has no [daq] table")
    daq = build_rig(rig).daq
    try:
        check_lifecycle(daq, rig.daq.rate_hz, rig.daq.range_v, rig.daq.channel)
    finally:
        daq.close()


def test_dmd_identity_and_status(hardware_rig: Path) -> None:
    from angvel.drivers.dmd.base import DmdState
    from angvel.drivers.dmd.lightcrafter import LightCrafter4500

    t = _device_table(hardware_rig, "dmd")
    kind = t.get("kind")
    if kind == "lightcrafter":
        dmd = LightCrafter4500()
    elif kind == "simulated":
        from angvel.drivers.dmd.emulator_usb import SimulatedDlpc350Backend

        dmd = LightCrafter4500(backend=SimulatedDlpc350Backend())
    else:
        pytest.fail(f"rig file {hardware_rig.name}: dmd.kind must be 'lightcrafter' or 'simulated', got {kind!r}",
                    pytrace=False)
    dmd.open()
    try:
        assert dmd.state == DmdState.IDLE
        ident = dmd.identity()
        assert "LightCrafter 4500" in ident.model and "0451" in ident.port and ident.firmware
        status = dmd.status()
        assert status.healthy, f"the DMD reports a fault: {status}"
        assert dmd.controller.hardware_status().init_done
        assert dmd.diagnostics()["hardware status"]
    finally:
        dmd.close()
    assert dmd.state == DmdState.CLOSED


def test_slm_shows_a_hologram_and_reads_it_back(hardware_rig: Path, request: pytest.FixtureRequest) -> None:
    t = _device_table(hardware_rig, "slm")
    if t.get("kind") != "qt":
        pytest.skip(f"slm.kind = {t.get('kind')!r}: only an SLM angvel drives on a screen ('qt') can be read back")
    pytest.importorskip("PySide6", reason="the Qt SLM needs PySide6 (pip install 'angvel[gui]')")
    request.getfixturevalue("qapp")
    from angvel.drivers.slm.qt_slm import DEFAULT_SETTLE_S, QtSLM
    from angvel.instrument.optics.hologram import petal_hologram
    from angvel.instrument.optics.slm_models import slm_model

    if "model" not in t or "screen" not in t:
        pytest.fail(f"rig file {hardware_rig.name}: slm.model and slm.screen are required for slm.kind = 'qt'",
                    pytrace=False)
    model = slm_model(t["model"])
    slm = QtSLM(model, t["screen"], serial=str(t.get("serial", "")), settle_s=float(t.get("settle_s", DEFAULT_SETTLE_S)))
    hologram = petal_hologram(4, 0.1 * min(model.width, model.height) * model.pitch_um, model)
    with slm:
        assert slm.identity().model == model.name
        slm.show(hologram)
        shown = slm.read_back()
    assert shown.shape == model.shape
    np.testing.assert_array_equal(shown, hologram.gray.astype(np.uint8))
