"""``angvel devices``: the probes find the simulated devices through the real transports (the
simulated pyusb backends, a pseudo-terminal) and report problems with their fix."""

from __future__ import annotations

import errno
import io
import json
import os
import subprocess
import sys
import types
from dataclasses import replace

import numpy as np
import pytest
import usb.backend
import usb.core
from serial.tools.list_ports_common import ListPortInfo

from angvel.drivers.commands import cmd_devices, run_devices
from angvel.drivers.daq.sim.core import SimDaqCore
from angvel.drivers.daq.sim.pty import SimulatedSerialDaq
from angvel.drivers.daq.sim.usb import SimUsbBackend
from angvel.drivers.discovery import (
    LIBUSB_FIX,
    NOTE,
    OK,
    PROBLEM,
    DiscoveryError,
    DiscoverySetup,
    Finding,
    ScreenList,
    ScreenReport,
    discover,
    probe_ni,
    probe_screens,
    probe_serial,
    probe_usb,
)
from angvel.drivers.dmd.emulator_usb import SimulatedDlpc350Backend

pytestmark = pytest.mark.usefixtures("no_leaked_threads")


@pytest.fixture
def setup(tmp_path) -> DiscoverySetup:
    """A setup that sees nothing of this machine: no ports, no USB backend, an empty rule
    directory, no screens, no NI."""
    return DiscoverySetup(
        list_ports=lambda: [], by_id_dir=tmp_path / "by-id", usb_backends=(), rule_dirs=(tmp_path,),
        list_screens=None, load_nidaqmx=None, linux=True, as_root=False,
    )


@pytest.fixture
def usb_daq_backend(paper_scene) -> SimUsbBackend:
    return SimUsbBackend(SimDaqCore(paper_scene, np.random.default_rng(0), paced=False))


@pytest.fixture
def pty_daq(paper_scene):
    dev = SimulatedSerialDaq(paper_scene, np.random.default_rng(0), paced=False)
    yield dev
    dev.close()


def _run(setup: DiscoverySetup, as_json: bool = False) -> tuple[int, str]:
    out = io.StringIO()
    status = run_devices(as_json, setup, out)
    return status, out.getvalue()


def test_simulated_lightcrafter_is_found_with_its_ids(setup):
    status, text = _run(replace(setup, usb_backends=(SimulatedDlpc350Backend(kernel_driver_attached=False),)))
    assert status == 0
    assert "0451:6401 DLP LightCrafter 4500" in text and "s/n SIM-LCR4500-0001" in text
    (lcr,) = [f for f in discover(replace(setup, usb_backends=(SimulatedDlpc350Backend(kernel_driver_attached=False),)))["usb"]
              if f.details.get("vid_pid") == "0451:6401"]
    assert lcr.status == OK and lcr.details["can_open"] is True and lcr.details["kernel_driver"] is None


def test_usbhid_holding_the_lightcrafter_is_reported():
    (lcr,) = probe_usb(SimulatedDlpc350Backend(kernel_driver_attached=True))
    assert lcr.status == NOTE and "usbhid holds interface(s) 0, 1" in lcr.summary
    assert lcr.details["kernel_driver"] == "usbhid on interface(s) 0, 1" and lcr.fix


def test_simulated_usb_daq_is_found_with_its_ids(setup, usb_daq_backend):
    status, text = _run(replace(setup, usb_backends=(usb_daq_backend,)))
    assert status == 0 and "1209:0001 angvel USB-bulk DAQ" in text and "s/n SIM0001" in text


def test_both_usb_devices_through_their_backends(usb_daq_backend):
    found = discover(DiscoverySetup(list_ports=lambda: [], usb_backends=(SimulatedDlpc350Backend(), usb_daq_backend),
                                    list_screens=None, load_nidaqmx=None, linux=False, as_root=False))
    assert [f.details["vid_pid"] for f in found["usb"]] == ["0451:6401", "1209:0001"]


def test_no_angvel_usb_device_is_a_note(usb_daq_backend):
    (f,) = probe_usb(usb_daq_backend, known={(0x0451, 0x6401): "LightCrafter"})
    assert f.status == NOTE and "1 other USB device" in f.summary


def test_pty_serial_port_appears_among_serial_ports(setup, pty_daq):
    status, text = _run(replace(setup, list_ports=lambda: [ListPortInfo(pty_daq.port)]))
    assert status == 0
    (port,) = discover(replace(setup, list_ports=lambda: [ListPortInfo(pty_daq.port)]))["serial"]
    assert port.name == pty_daq.port and port.status == OK and port.details["can_open"] is True
    assert pty_daq.port in text


def test_by_id_link_is_reported(tmp_path, pty_daq):
    by_id = tmp_path / "by-id"
    by_id.mkdir()
    (by_id / "usb-angvel_SIM-DAQ-1-if00").symlink_to(pty_daq.port)
    (port,) = probe_serial(lambda: [ListPortInfo(pty_daq.port)], by_id_dir=by_id)
    assert port.details["by_id"] == [str(by_id / "usb-angvel_SIM-DAQ-1-if00")]


def test_serial_permission_problem_has_its_fix(setup, pty_daq):
    asked: list[str] = []

    def cannot_open(path: str) -> bool:
        asked.append(path)
        return False

    status, text = _run(replace(setup, list_ports=lambda: [ListPortInfo(pty_daq.port)], can_open=cannot_open))
    assert status == 0 and asked == [pty_daq.port]
    (port,) = probe_serial(lambda: [ListPortInfo(pty_daq.port)], can_open=cannot_open)
    assert port.status == PROBLEM and "permission denied" in port.summary
    assert port.fix.startswith("sudo usermod -aG ") and "fix: sudo usermod -aG" in text
    assert "1 problem(s)" in text


def test_no_serial_port_is_a_note():
    (f,) = probe_serial(lambda: [])
    assert f.status == NOTE and "no serial port" in f.summary


class _NoLibusb(usb.backend.IBackend):
    """What a machine without libusb looks like to pyusb."""

    def enumerate_devices(self):
        raise usb.core.NoBackendError("No backend available")


def test_no_usb_backend_gives_a_finding_with_the_fix(setup):
    status, text = _run(replace(setup, usb_backends=(_NoLibusb(),)))
    assert status == 0
    (f, rule) = discover(replace(setup, usb_backends=(_NoLibusb(),)))["usb"]
    assert f.status == PROBLEM and "no USB backend" in f.summary and f.fix == LIBUSB_FIX
    assert "libusb-1.0" in text and rule.name == "udev rule"


class _DeniedLightCrafter(SimulatedDlpc350Backend):
    """A LightCrafter this user may not open: string descriptors fail with EACCES."""

    def ctrl_transfer(self, *args, **kwargs):
        raise usb.core.USBError("Access denied (insufficient permissions)", -3, errno.EACCES)


def test_usb_permission_problem_points_at_the_udev_rule(setup):
    found = discover(replace(setup, usb_backends=(_DeniedLightCrafter(),)))["usb"]
    lcr, rule = found
    assert lcr.status == PROBLEM and "permission denied" in lcr.summary and lcr.details["can_open"] is False
    assert "99-lightcrafter4500.rules" in lcr.fix
    assert rule.status == PROBLEM and "no udev rule" in rule.summary and "udevadm" in rule.fix


def test_installed_udev_rule_is_ok(setup, tmp_path):
    (tmp_path / "99-lcr.rules").write_text('SUBSYSTEM=="usb", ATTR{idVendor}=="0451", ATTR{idProduct}=="6401"\n')
    (rule,) = discover(setup)["usb"]
    assert rule.status == OK and rule.details["rule"] == str(tmp_path / "99-lcr.rules")


def test_missing_udev_rule_without_device_is_a_note(setup):
    (rule,) = discover(setup)["usb"]
    assert rule.status == NOTE and rule.fix.startswith("sudo cp docs/udev/99-lightcrafter4500.rules")


def test_json_parses(setup, usb_daq_backend, pty_daq):
    s = replace(setup, usb_backends=(usb_daq_backend,), list_ports=lambda: [ListPortInfo(pty_daq.port)])
    status, text = _run(s, as_json=True)
    data = json.loads(text)
    assert status == 0 and set(data) == {"serial", "usb", "screen", "ni", "problems"}
    assert data["serial"][0]["details"]["device"] == pty_daq.port
    assert data["usb"][0]["details"]["vid_pid"] == "1209:0001" and data["usb"][0]["status"] == "ok"
    assert data["problems"] == 0


def test_screens_report_geometry_refresh_and_panel_fit():
    screens = ScreenList("xcb", (ScreenReport(0, "DP-1", 0, 0, 2560, 1440, 59.94, 1.0),
                                 ScreenReport(1, "HDMI-1", 2560, 0, 912, 1140, 60.0, 1.0),
                                 ScreenReport(2, "HDMI-2", 3472, 0, 1920, 1080, 60.0, 1.0)))
    desk, dmd, slm = probe_screens(lambda: screens)
    assert desk.name == "0: DP-1" and "2560x1440 px at (0, 0), 59.94 Hz" in desk.summary
    assert desk.details["fits"] == [] and dmd.details["fits"] == ["LightCrafter 4500 video port"]
    assert "SLM PLUTO-2" in slm.details["fits"] and "native size of: " in slm.summary


def test_offscreen_screens_say_so():
    fs = probe_screens(lambda: ScreenList("offscreen", (ScreenReport(0, "", 0, 0, 800, 800, 60.0, 1.0),), True))
    assert fs[0].status == NOTE and "offscreen" in fs[0].summary and fs[1].name == "0: (no name)"


def test_screens_without_pyside6_is_a_note():
    def no_qt() -> ScreenList:
        raise ImportError("No module named 'PySide6'")

    (f,) = probe_screens(no_qt)
    assert f.status == NOTE and "angvel[gui]" in f.fix


def test_qt_that_cannot_list_screens_is_a_problem():
    from angvel.drivers.display.errors import DisplayBackendError

    def broken() -> ScreenList:
        raise DisplayBackendError("a Qt application without widgets is running; need a QApplication")

    (f,) = probe_screens(broken)
    assert f.status == PROBLEM and "without widgets" in f.summary and f.fix


def test_running_as_root_is_said(setup):
    assert [f.name for f in discover(setup)["serial"]] == ["serial ports"]
    notes = discover(replace(setup, as_root=True))["serial"]
    assert notes[-1].name == "permissions" and notes[-1].status == NOTE and "root" in notes[-1].summary


class _NiError(Exception):
    pass


def _fake_nidaqmx(devices=None, fail: Exception | None = None):
    def local():
        if fail is not None:
            raise fail
        return types.SimpleNamespace(devices=devices)

    return types.SimpleNamespace(system=types.SimpleNamespace(System=types.SimpleNamespace(local=local)),
                                 errors=types.SimpleNamespace(Error=_NiError))


def test_ni_devices_are_listed():
    dev = types.SimpleNamespace(name="Dev1", product_type="USB-6361", serial_num=0x1A2B3C)
    (f,) = probe_ni(lambda: _fake_nidaqmx([dev]))
    assert f.status == OK and f.name == "Dev1" and f.summary == "USB-6361, s/n 1A2B3C"


def test_ni_runtime_missing_is_a_problem_with_its_fix():
    (f,) = probe_ni(lambda: _fake_nidaqmx(fail=_NiError("DAQmx not found")))
    assert f.status == PROBLEM and "DAQmx not found" in f.summary and "installdriver" in f.fix


def test_ni_not_installed_is_a_note():
    def missing():
        raise ImportError("No module named 'nidaqmx'")

    (f,) = probe_ni(missing)
    assert f.status == NOTE and "angvel[ni]" in f.fix


def test_finding_rejects_an_unknown_status():
    with pytest.raises(DiscoveryError, match="'broken'"):
        Finding("usb", "x", "y", status="broken")
    with pytest.raises(DiscoveryError, match="'pci'"):
        Finding("pci", "x", "y")


def test_devices_is_an_angvel_subcommand():
    from angvel.instrument.cli import build_parser

    args = build_parser().parse_args(["devices", "--json"])
    assert args.func is cmd_devices and args.json is True


def test_angvel_devices_on_this_machine_exits_0_with_json():
    env = {**os.environ, "QT_QPA_PLATFORM": "offscreen"}
    proc = subprocess.run([sys.executable, "-m", "angvel.instrument.cli", "devices", "--json"],
                          capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert isinstance(data["problems"], int) and all(isinstance(data[k], list) for k in ("serial", "usb", "screen", "ni"))


# --- the opt-in hardware tests (tests/test_hardware.py, ``pytest --hardware RIG.toml``) ----------

TESTS = os.path.dirname(os.path.abspath(__file__))

#: Offscreen Qt screens: a desktop, the SLM (SDE1024, 1024 x 768) and the LightCrafter's video port.
QT_SCREENS = {"screens": [
    {"name": "Desktop", "x": 0, "y": 0, "width": 1280, "height": 800, "logicalDpi": 96, "logicalBaseDpi": 96, "dpr": 1},
    {"name": "SLM", "x": 1280, "y": 0, "width": 1024, "height": 768, "logicalDpi": 96, "logicalBaseDpi": 96, "dpr": 1},
    {"name": "DMD", "x": 2304, "y": 0, "width": 912, "height": 1140, "logicalDpi": 96, "logicalBaseDpi": 96, "dpr": 1},
]}

SIM_RIG = """\
[daq]
driver = "sim-serial"
rate_hz = {rate}
options = {{ paced = false }}

[dmd]
kind = "simulated"

[slm]
kind = "qt"
model = "SDE1024"
screen = "SLM"
settle_s = 0.0
"""


def _offscreen_env(tmp_path) -> dict[str, str]:
    config = tmp_path / "screens.json"
    config.write_text(json.dumps(QT_SCREENS))
    return {**os.environ, "QT_QPA_PLATFORM": f"offscreen:configfile={config}"}


def _pytest(args: list[str], env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rA",
         os.path.join(TESTS, "test_hardware.py"), *args],
        capture_output=True, text=True, timeout=600, cwd=os.path.dirname(TESTS), env=env,
    )


@pytest.mark.slow
def test_hardware_tests_are_skipped_without_the_option():
    proc = _pytest([])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    skipped = [line for line in proc.stdout.splitlines() if line.startswith("SKIPPED")]
    assert len(skipped) == 3 and all("run pytest --hardware RIG.toml" in line for line in skipped)
    assert "3 skipped" in proc.stdout and "passed" not in proc.stdout


@pytest.mark.slow
def test_hardware_option_runs_the_checks_against_a_simulated_rig(tmp_path):
    rig = tmp_path / "sim-rig.toml"
    rig.write_text(SIM_RIG.format(rate=100000.0))
    proc = _pytest(["--hardware", str(rig)], env=_offscreen_env(tmp_path))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for name in ("test_daq_conformance", "test_dmd_identity_and_status", "test_slm_shows_a_hologram_and_reads_it_back"):
        assert f"PASSED tests/test_hardware.py::{name}" in proc.stdout, proc.stdout
    assert "3 passed" in proc.stdout


@pytest.mark.slow
def test_hardware_daq_checks_use_the_rig_and_can_fail(tmp_path):
    rig = tmp_path / "too-fast.toml"
    rig.write_text(SIM_RIG.format(rate=1.0e6))  # beyond the simulated DAQ's 250 kHz
    proc = _pytest(["--hardware", str(rig), "-k", "daq"], env=_offscreen_env(tmp_path))
    assert proc.returncode == 1 and "FAILED tests/test_hardware.py::test_daq_conformance" in proc.stdout, proc.stdout


def test_screens_through_qt_offscreen_with_the_panels(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "angvel.instrument.cli", "devices", "--json"],
                          capture_output=True, text=True, timeout=120, env=_offscreen_env(tmp_path))
    assert proc.returncode == 0, proc.stderr
    screens = {f["details"].get("name"): f for f in json.loads(proc.stdout)["screen"] if f["status"] == "ok"}
    assert set(screens) == {"Desktop", "SLM", "DMD"}
    assert screens["DMD"]["details"]["fits"] == ["LightCrafter 4500 video port"]
    assert "SLM SDE1024" in screens["SLM"]["details"]["fits"]
    assert screens["SLM"]["details"]["width"] == 1024 and screens["SLM"]["details"]["refresh_hz"] > 0
