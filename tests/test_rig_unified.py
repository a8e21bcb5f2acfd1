"""One rig file for every device: the example rigs in docs/rigs load; the virtual bench's file
drives ``angvel measure --rig``, ``angvel daemon --rig`` and ``angvel validate --rig``; the
validation composition and the live path build their DAQ the same way."""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from angvel.drivers.bench import BenchDaq, BenchOptics, build_daq, build_rig
from angvel.drivers.bench.timing import DMD_LATENCY_VSYNCS, frame_timing
from angvel.drivers.dmd.video import Playback, PlaybackMode, make_video
from angvel.instrument.acquire.errors import RigConfigError
from angvel.instrument.acquire.rig import RigConfig, load_rig, rig_from_dict, virtual_bench
from angvel.instrument.optics.dmd_render import DiscTransit
from angvel.instrument.sim.grid import Grid
from angvel.instrument.sim.trajectory import ArcTrajectory
from angvel.instrument.validate.rig import validation_range_v

ROOT = Path(__file__).resolve().parents[1]
RIGS = ROOT / "docs" / "rigs"
DEADLINE_S = 90.0  # generous: a loaded 2-core machine


def test_the_paper_lab_rig_loads():
    rig = load_rig(RIGS / "paper-lab.toml")
    assert rig.can_validate and not rig.is_virtual
    assert (rig.daq.driver, rig.daq.range_v, rig.daq.options) == ("nidaqmx", 5.0, {"device": "Dev1", "terminal": "DIFF"})
    assert (rig.slm.kind, rig.slm.model, rig.slm.screen) == ("qt", "SDE1024", "HDMI-1")
    assert (rig.dmd.kind, rig.display.kind, rig.display.screen) == ("lightcrafter", "qt", "HDMI-2")
    assert rig.recording.directory == str(RIGS / "recordings")  # relative to the file
    assert validation_range_v(rig) == 5.0


def test_the_serial_daq_rig_loads_for_the_live_path_only():
    rig = load_rig(RIGS / "serial-daq.toml")
    assert rig.daq.driver == "serial" and rig.daq.options["url"].startswith("/dev/serial/by-id/")
    assert (rig.slm, rig.dmd, rig.display) == (None, None, None) and not rig.can_validate
    with pytest.raises(RigConfigError, match=r"no \[dmd\] section"):
        build_rig(rig)  # refused before any device is touched


def test_the_virtual_bench_rig_is_the_built_in_virtual_bench():
    rig = load_rig(RIGS / "virtual-bench.toml")
    assert rig.is_virtual and rig.can_validate and rig.simulated
    built_in = virtual_bench()
    for part in ("daq", "slm", "dmd", "display", "analysis", "processing", "recording"):
        assert getattr(rig, part) == getattr(built_in, part), part
    assert (rig.clock, rig.seed, rig.imperfections) == (built_in.clock, built_in.seed, built_in.imperfections)
    assert validation_range_v(rig) == 5.0  # the bench's photodetector, not the live path's DAQ
    assert RigConfig.virtual(seed=4, imperfections="none").daq.options["seed"] == 4


def test_an_inline_scene_table_is_the_scene(tmp_path):
    from angvel.instrument.sim.scene import load_scene

    text = (ROOT / "instrument" / "sim" / "scenes" / "paper.toml").read_text()
    inline = "\n".join(f"[analysis.scene.{line.strip()[1:]}" if line.startswith("[") else line
                       for line in text.splitlines())
    path = tmp_path / "rig.toml"
    path.write_text('[daq]\ndriver = "sim-serial"\n[analysis]\nmodel = "none"\n[analysis.scene]\n' + inline + "\n")
    rig = load_rig(path)
    assert isinstance(rig.analysis.scene, dict) and rig.analysis.scene_name == "inline scene"
    assert rig.analysis.load_scene() == load_scene("paper")
    path.write_text('[analysis.scene]\nbeam = { kind = "petals", l = 4, w0 = -3.0 }\n')
    with pytest.raises(RigConfigError, match="analysis.scene"):
        load_rig(path)


def test_the_bench_daq_of_a_virtual_rig_is_the_rigs_bench():
    rig = rig_from_dict({"rig": {"seed": 3, "imperfections": "none", "clock": "free"}, "dmd": {"kind": "simulated"},
                         "daq": {"driver": "bench", "range_v": 1.0}})
    daq = build_daq(rig)
    assert isinstance(daq, BenchDaq)
    daq.open()
    try:
        assert daq.bench.imperfections.rin_per_rthz == 0.0 and not daq.bench.clock.paced
        daq.configure(100_000.0, 1.0, 0)
        daq.start()
        block = daq.read()
        daq.stop()
    finally:
        daq.close()
    # nothing shown on its bench: the dark level, to one LSB (no noise without imperfections)
    dark = BenchOptics().dark_v
    assert np.all(np.abs(block.samples - dark) <= 1.0 / 32768)


def _vsync24_video():
    transit = DiscTransit(ArcTrajectory(1200.0, 1250.0, 0.0, 400.0), 20.0, 100e3, Grid(986, 616))
    video = make_video(transit, Playback())
    assert video.playback.mode is PlaybackMode.VSYNC_24 and video.playback.binary_per_video_frame > 1
    return video


def test_one_frame_timing_for_scheduled_and_measured_flips():
    """The virtual bench passes scheduled VSYNCs, the hardware rig measured flip times: the
    same function turns either into binary frame times, one DMD latency later."""
    video = _vsync24_video()
    vsync = 1 / 60
    sent = 10 + np.arange(video.n_video_frames) * video.playback.vsyncs_per_video_frame
    t = frame_timing(video, sent, vsync)
    per = video.playback.binary_per_video_frame
    assert t.start_s.size == video.n_binary_frames and t.duration_s == pytest.approx(video.sequence.timing.period_us * 1e-6)
    assert t.start_s[0] == pytest.approx((10 + DMD_LATENCY_VSYNCS) * vsync) == t.mirrors_on_s
    assert t.start_s[per] == pytest.approx(t.start_s[0] + video.playback.vsyncs_per_video_frame * vsync)
    assert np.all(np.diff(t.start_s) > 0) and t.end_s > t.start_s[-1] + t.duration_s * 0.99
    # measured flips a few µs late (host clock jitter) give the frame times that much later
    jitter = frame_timing(video, sent + 3e-6 / vsync, vsync)
    assert np.allclose(jitter.start_s - t.start_s, 3e-6)


# --- one file, three commands ------------------------------------------------------------------


@pytest.fixture
def bench_file(tmp_path) -> Path:
    """docs/rigs/virtual-bench.toml, free-running and without a model (quick to start)."""
    text = (RIGS / "virtual-bench.toml").read_text()
    text = text.replace("paced = true ", "paced = false").replace('model = "default"', 'model = "none"')
    path = tmp_path / "virtual-bench.toml"
    path.write_text(text)
    rig = load_rig(path)
    assert rig.daq.options["paced"] is False and rig.analysis.model == "none"
    return path


def test_one_rig_file_drives_measure(bench_file, tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "angvel.instrument.acquire.commands", "measure", "--rig", str(bench_file),
         "--duration", "1"],
        cwd=tmp_path, capture_output=True, text=True, timeout=DEADLINE_S,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "on virtual bench (sim-serial)" in proc.stdout


def test_one_rig_file_drives_the_daemon(bench_file, tmp_path):
    status = tmp_path / "status.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "angvel.instrument.acquire.commands", "daemon", "--rig", str(bench_file),
         "--status-file", str(status)],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        deadline = time.monotonic() + DEADLINE_S
        st = None
        while time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()
            try:
                st = json.loads(status.read_text())
            except FileNotFoundError:
                st = None
            if st is not None and st["state"] == "running" and st["daq"]["samples"] > 0:
                break
            time.sleep(0.1)
        assert st is not None and st["daq"]["driver"] == "sim-serial", st
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=DEADLINE_S)
    assert proc.returncode == 0, err
    assert json.loads(status.read_text())["state"] == "stopped"


def test_one_rig_file_drives_validate(bench_file, tmp_path, caplog):
    from angvel.instrument.validate.commands import add_subcommands

    parser = argparse.ArgumentParser(prog="angvel")
    add_subcommands(parser.add_subparsers(dest="command", required=True))
    out = tmp_path / "val"
    args = parser.parse_args(["validate", "--rig", str(bench_file), "--grid", "R=1200,phi=0,D=1250:1280:2,omega=300",
                              "--quiet", "--out", str(out)])
    with caplog.at_level("INFO", logger="angvel.drivers.bench.factory"):
        status = args.func(args)
    report = json.loads((out / "report.json").read_text())
    assert status == 0 and report["n_runs"] == 2 and report["passed"]
    assert report["rig"]["rig"] == "virtual bench" and report["rig"]["imperfections"]["slm_bit_depth"] == 8
    assert any("records the bench's photodetector" in r.getMessage() for r in caplog.records)
