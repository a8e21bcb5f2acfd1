"""A rig of simulated devices behind their real transports, from one rig file
(docs/rigs/simulated-devices.toml): the Qt SLM on an offscreen screen, the LightCrafter 4500
driver over pyusb on the DLPC350 emulator's backend with its video port on a second offscreen
screen, the serial driver on the simulated DAQ's pseudo-terminal — coupled by the virtual
bench's physics (:mod:`angvel.drivers.bench.coupled`).

* the file's keys are checked, each error naming its key;
* the light is physical: the beam is the virtual bench's for the hologram read back from the
  SLM's window, and the DAQ's samples during each frame the video window showed are the beam's
  power on that frame's mirrors through the detector;
* the one file drives ``angvel measure``, ``angvel daemon``, ``angvel validate`` and ``angvel
  gui`` (subprocesses, as a user runs them, on offscreen screens) and the wizard (in process).
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
RIGS = ROOT / "docs" / "rigs"
SCREENS = RIGS / "simulated-screens.json"
# In this process: the offscreen screens every Qt test module sets (they include the SLM
# 1024 x 768 and DMD 912 x 1140 the rig file names; the first module to start Qt decides, so all
# set the same ones). Subprocesses get the rig's own docs/rigs/simulated-screens.json.
from rig_helpers import use_offscreen_screens  # noqa: E402

use_offscreen_screens()

from angvel.instrument.acquire.errors import RigConfigError  # noqa: E402
from angvel.instrument.acquire.rig import load_rig, rig_from_dict  # noqa: E402
from rig_helpers import require_screens, wait_for_running_daemon  # noqa: E402

DEADLINE_S = 90.0  # generous: a loaded 2-core machine
STEP_MS = 60_000
#: A small grid: two D at Ω = 1000 rad/s, 52 frames each (2.6 s of video at 20 Hz).
GRID = "R=1200,phi=0,D=1250:1280:2,omega=1000"


def _rig_file(tmp_path: Path, imperfections: str = "default") -> Path:
    """docs/rigs/simulated-devices.toml without a model (quick to start) and with no settle
    wait; ``imperfections`` of its light."""
    text = (RIGS / "simulated-devices.toml").read_text()
    text = text.replace('model = "default"', 'model = "none"').replace("settle_s = 0.2", "settle_s = 0.0")
    text = text.replace('imperfections = "default"', f'imperfections = "{imperfections}"')
    path = tmp_path / "simulated-devices.toml"
    path.write_text(text)
    rig = load_rig(path)
    assert rig.simulated_devices and not rig.is_virtual and rig.can_validate and not rig.simulated
    assert rig.analysis.model == "none" and rig.slm.settle_s == 0.0 and rig.imperfections == imperfections
    return path


def _env() -> dict:
    return {**os.environ, "QT_QPA_PLATFORM": f"offscreen:configfile={SCREENS}"}


def _angvel(*args: str, cwd: Path, timeout: float = DEADLINE_S) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "angvel.instrument.cli", *args], cwd=cwd, env=_env(),
                          capture_output=True, text=True, timeout=timeout)


def _on_a_pty(identity: str) -> bool:
    """The live path's DAQ is the simulated DAQ on a pseudo-terminal, read by the serial driver."""
    return " SIM-DAQ-1 " in identity and "at serial port '/dev/pts/" in identity


@pytest.fixture
def screens(qapp):
    return require_screens(("SLM", "DMD"))


# -- the rig file ------------------------------------------------------------------------------------


def test_the_file_composes_the_real_drivers_on_simulated_devices_without_opening_them():
    from angvel.drivers.bench.coupled import CoupledLight
    from angvel.drivers.compose import build_rig
    from angvel.drivers.daq import DaqState
    from angvel.drivers.daq.sim.pty import SimSerialDaqDriver
    from angvel.drivers.dmd.base import DmdState
    from angvel.drivers.dmd.emulator_usb import SimulatedDlpc350Backend
    from angvel.drivers.dmd.lightcrafter import LightCrafter4500
    from angvel.drivers.dmd.qt_video import QtVideoPort
    from angvel.drivers.slm.qt_slm import QtSLM

    config = load_rig(RIGS / "simulated-devices.toml")
    assert (config.dmd.kind, config.dmd.transport) == ("lightcrafter", "emulated")
    assert (config.slm.kind, config.slm.screen, config.display.kind, config.display.screen) == ("qt", "SLM", "qt", "DMD")
    with build_rig(config) as rig:
        assert isinstance(rig.light, CoupledLight)
        assert isinstance(rig.slm, QtSLM) and not rig.slm.is_open
        assert isinstance(rig.dmd, LightCrafter4500) and rig.dmd.state is DmdState.CLOSED
        assert isinstance(rig.light.backend, SimulatedDlpc350Backend) and rig.light.backend.device.history == []
        assert isinstance(rig.display, QtVideoPort)
        assert isinstance(rig.daq, SimSerialDaqDriver) and rig.daq.state is DaqState.CLOSED
        assert rig.screen_sink("slm") == rig.light.slm_screen and rig.screen_sink("display") == rig.light.video_screen
    assert load_rig(RIGS / "paper-lab.toml").dmd.transport == "usb"  # the default: the device over USB


def _emulated(**sections) -> dict:
    """A rig of simulated devices as a dict, with ``sections`` replacing its tables."""
    base = {
        "daq": {"driver": "sim-serial"},
        "slm": {"kind": "qt", "screen": "SLM"},
        "dmd": {"kind": "lightcrafter", "transport": "emulated"},
        "display": {"kind": "qt", "screen": "DMD"},
        "analysis": {"model": "none"},
    }
    return {**base, **sections}


@pytest.mark.parametrize(("data", "message"), [
    (_emulated(dmd={"kind": "lightcrafter", "transport": "wifi"}), r"dmd\.transport: must be one of usb, emulated"),
    (_emulated(dmd={"kind": "simulated", "transport": "emulated"}, slm={"kind": "simulated"},
               display={"kind": "simulated"}), r"dmd\.transport: is the transport of a LightCrafter"),
    (_emulated(daq={"driver": "bench"}), r"daq\.driver must be 'sim-serial' with dmd\.transport = 'emulated'"),
    (_emulated(slm={"kind": "external"}), r"slm\.kind must be 'qt' with dmd\.transport = 'emulated'"),
    (_emulated(display={"kind": "simulated"}), r"display\.kind must be 'qt' with dmd\.transport = 'emulated'"),
    (_emulated(daq={"driver": "sim-serial", "options": {"scene": "paper"}}), r"daq\.options\.scene: describes a simulated flow"),
    (_emulated(daq={"driver": "sim-serial", "options": {"paced": False}}), r"daq\.options\.paced must be true"),
    (_emulated(rig={"clock": "paced"}), r"rig\.clock sets up the virtual bench's clock"),
])
def test_a_bad_rig_of_simulated_devices_names_the_key(data, message):
    with pytest.raises(RigConfigError, match=message):
        rig_from_dict(data, where="r.toml")


def test_seed_and_imperfections_set_up_the_simulated_light():
    rig = rig_from_dict(_emulated(rig={"seed": 3, "imperfections": "none"}))
    assert (rig.seed, rig.imperfections, rig.simulated_devices) == (3, "none", True)
    with pytest.raises(RigConfigError, match=r"rig\.seed sets up the virtual bench; it has no meaning with "
                                             r"dmd\.kind = 'lightcrafter' over USB"):
        rig_from_dict(_emulated(rig={"seed": 3}, dmd={"kind": "lightcrafter"}, daq={"driver": "serial",
                                                                                    "options": {"url": "/dev/x"}}))


# -- the physics, through the real transports ---------------------------------------------------------


def test_the_daq_samples_the_light_the_slm_and_video_windows_make(screens, tmp_path):
    """Through the Qt windows, pyusb and the pty: the beam is the virtual bench's for the
    hologram read back from the SLM's screen (the same optics code, bit for bit); during each
    frame the video window showed, the DAQ reads G·Σ(beam on the frame's mirrors) + dark (dark
    only between the LUT entry's end and the next VSYNC); a dark SLM window gives no beam."""
    from angvel.drivers.bench import BenchImperfections, BenchOptics, VirtualBench
    from angvel.drivers.compose import build_rig
    from angvel.drivers.dmd.video import hold_video
    from angvel.instrument.optics.dmd_render import DiscTransit
    from angvel.instrument.sim.scene import load_scene
    from angvel.instrument.sim.trajectory import ArcTrajectory
    from angvel.instrument.validate.rig import AcquisitionSettings
    from angvel.instrument.validate.run import HologramDesign

    config = load_rig(_rig_file(tmp_path, imperfections="none"))  # a noiseless detector
    scene = load_scene("paper")
    with build_rig(config) as rig:
        v = rig.open_validation()
        assert "angvel simulated DLPC350" in str(rig.dmd.identity())  # the driver, over pyusb, on the emulator
        assert rig.light.backend.device.history  # ... the one the light feeds the video window's frames to
        hologram = HologramDesign().make(scene, v.panel)
        v.show_hologram(hologram)
        assert rig.light.prepare(DEADLINE_S)
        beam = rig.light.light.mirror_power_w
        with VirtualBench(replace(BenchImperfections.none(), slm_bit_depth=8), rng=np.random.default_rng(0)) as bench:
            bench.show_hologram(hologram)
            assert beam is not None and np.array_equal(beam, bench.mirror_power_w)

        transit = DiscTransit(ArcTrajectory(1200.0, 1250.0, 0.0, 1000.0), scene.particle.radius, scene.fs, scene.grid)
        video = hold_video(transit, 20.0)  # 52 frames of 3 VSYNCs
        v.upload(video)
        frames_before = rig.light.frames
        rec = v.record(video, AcquisitionSettings(rate_hz=20_000.0, range_v=5.0, dark_s=0.15))
        assert rec.lost_samples == 0 and rig.light.frames - frames_before >= video.n_video_frames
        g, dark, lsb = BenchOptics().gain_v_per_w, BenchOptics().dark_v, 5.0 / 32768
        fs, d = rec.fs_hz, rec.frame_duration_s
        levels = []
        for k in range(video.n_binary_frames):
            expected = g * beam[video.binary_frame(k)].sum() + dark
            i0 = int(math.ceil((rec.frame_start_s[k] + 0.25 * d) * fs))
            i1 = int(math.floor((rec.frame_start_s[k] + 0.75 * d) * fs))
            seen = rec.samples[i0:i1]
            lit, gap = np.abs(seen - expected) <= 2 * lsb, np.abs(seen - dark) <= 2 * lsb
            # lit, but for the sample or two at each VSYNC: the HOLD entry lasts 99.5 % of a VSYNC
            assert np.all(lit | gap) and lit.mean() > 0.9, (k, seen.min(), seen.max(), expected)
            levels.append(expected)
        assert max(levels) > dark + 0.05  # the disc crosses the petals: real light, not the dark level
        before = rec.samples[: int(rec.dark_before_s[1] * fs)]
        assert np.all(np.abs(before - dark) <= 2 * lsb)  # no light before the first frame

        v.show_hologram(np.zeros(v.panel.shape, dtype=np.uint8))  # a dark SLM window
        assert rig.light.prepare(DEADLINE_S) and rig.light.light.mirror_power_w is None


# -- one file, every command -------------------------------------------------------------------------


def test_the_file_drives_measure(tmp_path):
    from angvel.instrument.acquire.recording import open_recording

    rig_file = _rig_file(tmp_path)
    record = tmp_path / "run.h5"
    proc = _angvel("measure", "--rig", str(rig_file), "--duration", "1", "--record", str(record), cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    with open_recording(record) as rec:
        daq = rec.config["daq"]
        assert daq["driver"] == "sim-serial" and _on_a_pty(daq["identity"]), daq
        signal_v = np.asarray(rec.signal[:])
        lost = sum(r["stop"] - r["start"] for r in rec.lost)
    # the simulated photodetector with no video playing: its dark level and noise, no flow's
    # bursts; samples a loaded machine lost are NaN in the recording, each listed in `lost`
    kept = signal_v[np.isfinite(signal_v)]
    assert signal_v.size - kept.size == lost
    assert kept.size >= 50_000
    assert abs(float(np.median(kept)) - 5e-3) < 1e-3 and float(kept.max()) < 0.05


def test_the_file_drives_the_daemon(tmp_path):
    rig_file = _rig_file(tmp_path)
    status = tmp_path / "status.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "angvel.instrument.cli", "daemon", "--rig", str(rig_file), "--status-file", str(status)],
        cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        st = wait_for_running_daemon(proc, status, DEADLINE_S, min_samples=20_000)
        assert st["daq"]["driver"] == "sim-serial" and _on_a_pty(st["daq"]["identity"]), st
        assert st["daq"]["lost_samples"] == 0, st
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=DEADLINE_S)
    assert proc.returncode == 0, err
    assert json.loads(status.read_text())["state"] == "stopped"


def test_the_file_drives_validate(tmp_path):
    rig_file = _rig_file(tmp_path)
    out = tmp_path / "val"
    proc = _angvel("validate", "--rig", str(rig_file), "--grid", GRID, "--daq-rate", "20000", "--quiet",
                   "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["passed"] and report["n_runs"] == 2
    assert min(r["correlation"] for r in report["runs"]) > 0.99  # like the virtual bench's (≈ 0.999)
    assert all(r["lost_samples"] == 0 for r in report["runs"])
    rig = report["rig"]
    assert rig["rig"] == "simulated devices" and rig["imperfections"]["slm_bit_depth"] == 8
    assert "pyusb on the emulated DLPC350" in rig["dmd"] and "screen 'SLM'" in rig["slm"]
    frames = sum(r["n_frames"] for r in report["runs"])
    assert rig["video frames"] >= frames and rig["vsyncs"] >= 3 * frames and rig["slm frames computed"] >= 1
    assert report["settings"]["frame_rate_hz"] == 20.0  # the rig of simulated devices' default


def test_the_file_drives_the_gui(tmp_path):
    """``angvel gui --rig`` on offscreen screens: the SLM and DMD rows connect to the Qt SLM and
    the emulated LightCrafter, a live run on the pty DAQ starts, the window is saved, exit 0."""
    rig_file = _rig_file(tmp_path)
    shot = tmp_path / "main.png"
    proc = _angvel("gui", "--rig", str(rig_file), "--screenshot", str(shot), "--after", "1", cwd=tmp_path)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log
    assert shot.stat().st_size > 10_000
    assert re.search(r"SLM connected: Cambridge Correlators SDE1024 \(qt screen 'SLM'\), s/n SIM-QT-SLM", log), log
    assert re.search(r"DMD connected: DLP LightCrafter 4500 \(DLPC350\) at USB VID 0x0451 PID 0x6401, "
                     r"firmware angvel simulated DLPC350", log), log
    assert re.search(r"sim-serial\[/dev/pts/\d+\]: opened angvel SIM-DAQ-1", log), log


# -- the lab window and the wizard, in process ----------------------------------------------------------


def test_the_lab_window_shows_the_rigs_slm_and_dmd_and_runs_live(qtbot, screens, tmp_path):
    from PySide6.QtCore import QSettings

    from angvel.gui.devices import CONNECTED
    from angvel.gui.main_window import MainWindow

    config = load_rig(_rig_file(tmp_path))
    win = MainWindow(config, virtual=False, settings=QSettings(str(tmp_path / "gui.ini"), QSettings.Format.IniFormat))
    win.show()
    panel = win.device_panel
    try:
        win.connect_device("SLM")
        win.connect_device("DMD")
        qtbot.waitUntil(lambda: panel.state_of("SLM") == CONNECTED and panel.state_of("DMD") == CONNECTED,
                        timeout=STEP_MS)
        assert "(qt screen 'SLM')" in panel.infos["SLM"].identity
        assert "firmware angvel simulated DLPC350" in panel.infos["DMD"].identity
        assert "on screen 'DMD'" in panel.infos["DMD"].detail
        win.start()
        qtbot.waitUntil(lambda: win.run_state in ("running", "failed"), timeout=STEP_MS)
        assert win.run_state == "running", win.banner.text()
        qtbot.waitUntil(lambda: win.stats.last_status is not None and win.stats.last_status["daq"]["samples"] > 20_000,
                        timeout=STEP_MS)
        assert _on_a_pty(panel.infos["DAQ"].identity), panel.infos["DAQ"]
        win.stop()
        qtbot.waitUntil(lambda: win.run_state not in ("running", "starting", "stopping"), timeout=STEP_MS)
    finally:
        win.close()
        qtbot.waitUntil(lambda: win.closed, timeout=STEP_MS)


def test_the_wizard_runs_a_grid_on_the_rig_of_simulated_devices(qtbot, screens, tmp_path):
    from PySide6.QtWidgets import QWizard

    from angvel.gui.wizard import ValidationWizard
    from angvel.gui.wizard.grid_fields import GridFields, RangeSpec

    config = load_rig(_rig_file(tmp_path))
    w = ValidationWizard(rig=config, out_dir=tmp_path / "out")
    qtbot.addWidget(w)
    w.show()
    try:
        setup = w.setup_page
        setup.connect_devices()
        qtbot.waitUntil(lambda: setup.isComplete() or setup.message.is_error, timeout=STEP_MS)
        assert setup.isComplete(), setup.message.text()
        rows = {setup.devices.item(r, 0).text(): setup.devices.item(r, 1).text() for r in range(3)}
        assert "qt screen 'SLM'" in rows["SLM"] and "simulated DLPC350" in rows["DMD"] and "SIM-DAQ-1" in rows["DAQ"]
        assert w.state.fields.frame_rate_hz == 20.0  # the rig of simulated devices' default
        w.next()
        w.grid_page.set_fields(GridFields(1200.0, 0.0, RangeSpec(1250.0, 1250.0, 1), RangeSpec(1000.0, 1000.0, 1),
                                          frame_rate_hz=20.0, daq_rate_hz=20_000.0))
        qtbot.waitUntil(lambda: not w.grid_page.checking, timeout=STEP_MS)
        assert w.grid_page.isComplete(), w.grid_page.message.text()
        w.next()
        qtbot.waitUntil(lambda: w.preview_page.preview is not None, timeout=STEP_MS)
        w.next()
        with qtbot.waitSignal(w.run_page.run_finished, timeout=STEP_MS):
            w.run_page.start()
        outcome = w.state.outcome
        assert outcome.complete and outcome.result.mean > 0.99, outcome.result.correlations
        assert outcome.result.rig["rig"] == "simulated devices" and outcome.runs[0].lost_samples == 0
        assert w.button(QWizard.WizardButton.NextButton).isEnabled()
    finally:
        w.shutdown()
        qtbot.waitUntil(lambda: not w.state.device.alive and not w.state.compute.alive, timeout=STEP_MS)
