"""One rig file for every device: the example rigs in docs/rigs load and compose
(:func:`angvel.drivers.compose.build_rig`) without opening a device; a bench DAQ on the virtual
bench is that bench's; one frame-timing function for the virtual and the hardware rig. (That
one file drives ``angvel measure``, ``daemon`` and ``validate`` is tests/test_one_rig.py.)"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from angvel.drivers.bench import BenchOptics
from angvel.drivers.compose import build_rig
from angvel.drivers.daq.sim.bench import BenchDaq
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


def test_the_paper_lab_rig_loads_and_composes_without_opening_a_device():
    rig = load_rig(RIGS / "paper-lab.toml")
    assert rig.can_validate and not rig.is_virtual
    assert (rig.daq.driver, rig.daq.range_v, rig.daq.options) == ("nidaqmx", 5.0, {"device": "Dev1", "terminal": "DIFF"})
    assert (rig.slm.kind, rig.slm.model, rig.slm.screen) == ("qt", "SDE1024", "HDMI-1")
    assert (rig.dmd.kind, rig.display.kind, rig.display.screen) == ("lightcrafter", "qt", "HDMI-2")
    assert rig.recording.directory == str(RIGS / "recordings")  # relative to the file
    assert validation_range_v(rig) == 5.0
    from angvel.drivers.daq import DaqState
    from angvel.drivers.daq.nidaqmx_driver import NiDaqmxDriver
    from angvel.drivers.dmd.base import DmdState
    from angvel.drivers.dmd.lightcrafter import LightCrafter4500
    from angvel.drivers.dmd.qt_video import QtVideoPort
    from angvel.drivers.slm.qt_slm import QtSLM

    # every device the file names, made and closed: no NI runtime, USB device or screen needed
    with build_rig(rig) as devices:
        assert isinstance(devices.daq, NiDaqmxDriver) and devices.daq.state is DaqState.CLOSED
        assert isinstance(devices.slm, QtSLM) and not devices.slm.is_open
        assert devices.slm.constraints.name == "SDE1024"
        assert isinstance(devices.dmd, LightCrafter4500) and devices.dmd.state is DmdState.CLOSED
        assert isinstance(devices.display, QtVideoPort)


def test_the_serial_daq_rig_composes_for_the_live_path_only():
    rig = load_rig(RIGS / "serial-daq.toml")
    assert rig.daq.driver == "serial" and rig.daq.options["url"].startswith("/dev/serial/by-id/")
    assert (rig.slm, rig.dmd, rig.display) == (None, None, None) and not rig.can_validate
    from angvel.drivers.daq.serial_driver import SerialDaqDriver

    with build_rig(rig) as devices:
        assert isinstance(devices.daq, SerialDaqDriver)  # made, not opened: the port need not exist
        assert (devices.slm, devices.dmd, devices.display) == (None, None, None)
        with pytest.raises(RigConfigError, match=r"serial-daq.toml' has no \[dmd\] section"):
            devices.open_validation()  # refused before any device is touched


def test_daq_options_the_driver_refuses_name_the_key():
    """The loader checks option names against the driver; the driver's own check of a value
    reaches the caller of build_rig as a RigConfigError naming daq.options."""
    rig = rig_from_dict({"daq": {"driver": "bench", "options": {"imperfections": "some"}}}, source="r.toml")
    with pytest.raises(RigConfigError, match=r"r.toml: daq.options: .*imperfections must be one of"):
        build_rig(rig)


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
    """daq.driver = "bench" on the virtual bench: the live path's DAQ samples the very bench the
    validation drives (its seed, imperfections and clock are the rig's)."""
    rig = rig_from_dict({"rig": {"seed": 3, "imperfections": "none", "clock": "free"}, "dmd": {"kind": "simulated"},
                         "daq": {"driver": "bench", "range_v": 1.0, "options": {"block_samples": 1000}}})
    with build_rig(rig) as devices:
        daq = devices.daq
        assert isinstance(daq, BenchDaq)
        bench = devices.open_validation()
        assert daq.signal is bench and daq is not bench.daq  # a second DAQ on the same photodetector
        assert bench.imperfections.rin_per_rthz == 0.0 and not bench.clock.paced
        assert (devices.slm, devices.dmd, devices.display) == (bench.slm, bench.dmd, bench.port)
        assert daq.open().port == "virtual bench"
        daq.configure(100_000.0, 1.0, 0)
        daq.start()
        block = daq.read()
        daq.stop()
        daq.close()
        assert block.samples.size == 1000  # the rig's daq.options reach the bench's DAQ
    # nothing shown on the bench: the dark level, to one LSB (no noise without imperfections)
    dark = BenchOptics().dark_v
    assert np.all(np.abs(block.samples - dark) <= 1.0 / 32768)


def test_the_registrys_bench_daq_samples_a_dark_detector_of_its_own():
    """Made by the registry (no bench), the bench DAQ records the bench detector's dark level
    and its noise: ``imperfections = "none"`` to one LSB, the default noise visibly."""
    from angvel.drivers.daq import create_driver

    def dark_block(imperfections: str) -> np.ndarray:
        daq = create_driver("bench", seed=1, imperfections=imperfections)
        try:
            assert daq.open().port == "dark detector"
            daq.configure(100_000.0, 1.0, 0)
            daq.start()
            return daq.read().samples
        finally:
            daq.close()

    quiet, noisy = dark_block("none"), dark_block("default")
    dark = BenchOptics().dark_v
    assert np.all(np.abs(quiet - dark) <= 1.0 / 32768)
    assert 10 / 32768 < noisy.std() < 1e-3 and abs(noisy.mean() - dark) < 2e-3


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
