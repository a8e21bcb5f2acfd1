"""The virtual bench couples SLM, DMD and DAQ physically on one clock: the DAQ sees the sum of
the beam's power over the mirrors that are on, one VSYNC after the frame is sent; a different
hologram gives a different beam; the imperfections are the documented ones."""

from __future__ import annotations

import math
import time
import types

import numpy as np
import pytest
from angvel.drivers.bench import (
    DMD_LATENCY_VSYNCS,
    BenchImperfections,
    BenchOptics,
    VirtualBench,
)
from angvel.drivers.daq.errors import DaqConfigError
from angvel.drivers.daq.sim.photodetector import DetectorNoise, OneOverFDrift, Photodetector
from angvel.drivers.dmd.video import Playback, PlaybackMode, make_video
from angvel.instrument.optics.dmd_render import DiscTransit
from angvel.instrument.optics.fields import InputBeam, gaussian_area_deviation
from angvel.instrument.optics.hologram import petal_hologram
from angvel.instrument.sim.grid import Grid
from angvel.instrument.sim.trajectory import ArcTrajectory
from angvel.instrument.validate.rig import AcquisitionSettings
from scipy import signal

PAPER_GRID = Grid(986, 616)


def hologram(bench, l=4):
    return petal_hologram(l, 1000.0, bench.panel, input_beam=InputBeam(2500.0), carrier=bench.optics.carrier)


@pytest.fixture(scope="module")
def ideal_bench():
    bench = VirtualBench(BenchImperfections.none(), rng=np.random.default_rng(0))
    bench.show_hologram(hologram(bench))
    yield bench
    bench.close()


def held_video(omega=655.0, D=1250.0, hold_s=1 / 60):
    transit = DiscTransit(ArcTrajectory(1200.0, D, 0.0, omega), 20.0, 100e3, PAPER_GRID)
    return make_video(transit, Playback(mode=PlaybackMode.HOLD, hold_s=hold_s))


def test_dmd_frames_set_the_daq_signal(ideal_bench):
    """Each held frame's samples equal G·Σ(power on its lit mirrors) + dark, and successive
    frames (discs at other places on the petals) give other values."""
    bench = ideal_bench
    video = held_video()
    bench.upload(video)
    rec = bench.record(video, AcquisitionSettings(rate_hz=20_000.0, range_v=5.0))
    fs, g, dark = rec.fs_hz, bench.optics.gain_v_per_w, bench.optics.dark_v
    lsb = 5.0 / 32768
    levels = []
    for k in (10, 30, 40, 50):
        expected = g * bench.mirror_power_w[video.binary_frame(k)].sum() + dark
        i0 = int(math.ceil((rec.frame_start_s[k] + 1e-4) * fs))
        i1 = int(math.floor((rec.frame_start_s[k] + 0.9 * rec.frame_duration_s) * fs))
        seen = rec.samples[i0:i1]
        assert np.all(np.abs(seen - expected) <= lsb), (k, seen.min(), seen.max(), expected)
        levels.append(expected)
    assert len({round(v, 4) for v in levels}) == 4  # a frame change changes the signal
    # dark before the video and during the VSYNC of DMD latency after the first flip
    first_on = rec.frame_start_s[0]
    before = rec.samples[: int((first_on - 1e-4) * fs)]
    assert np.all(np.abs(before - dark) <= lsb)
    assert first_on - rec.dark_before_s[1] == pytest.approx(DMD_LATENCY_VSYNCS / 60.0, abs=1e-9)


def test_the_dmd_driver_and_emulator_share_the_bench_clock(ideal_bench):
    bench = ideal_bench
    t0 = bench.clock.now()
    ticks = bench.clock.next_tick
    bench.upload(held_video(omega=600.0))  # the driver waits for the emulator's validation
    assert bench.clock.now() > t0 + bench.backend.device.behaviour.validation_busy_s
    assert bench.clock.next_tick > ticks  # VSYNCs went by while the driver waited


def test_a_wrong_hologram_changes_the_beam(ideal_bench):
    """l = 3 instead of 4: 6 petals instead of 8 on the ring r = w0·√(l/2) at the DMD."""
    bench = ideal_bench

    def petals(power):
        a = bench.placement.array
        rows, cols = np.nonzero(power > 0)
        x, y = bench.placement.mirror_beam_px(rows, cols)
        r = np.hypot(x, y)
        phi = np.arctan2(y, x)
        counts = []
        for l in (3, 4):
            ring = np.abs(r - 93.84 * math.sqrt(l / 2)) < 3.0
            hist, _ = np.histogram(phi[ring], bins=144, range=(-math.pi, math.pi), weights=power[rows, cols][ring])
            n_in, _ = np.histogram(phi[ring], bins=144, range=(-math.pi, math.pi))
            mean = hist / np.maximum(n_in, 1)
            ext = np.concatenate([mean, mean, mean])
            peaks, _ = signal.find_peaks(ext, prominence=0.3 * mean.max())
            counts.append(int(np.count_nonzero((peaks >= 144) & (peaks < 288))))
        del a
        return counts

    right = bench.mirror_power_w.copy()
    bench.show_hologram(hologram(bench, l=3))
    wrong = bench.mirror_power_w.copy()
    bench.show_hologram(hologram(bench, l=4))
    assert petals(right)[1] == 8 and petals(wrong)[0] == 6
    assert np.max(np.abs(right - wrong)) > 0.3 * right.max()
    # all first-order light lands on the mirrors: Σ power = efficiency × laser power
    assert right.sum() == pytest.approx(bench.slm.first_order_efficiency() * bench.optics.laser_power_w, rel=2e-3)


def test_default_imperfections_are_the_papers_7_percent_beam():
    imp = BenchImperfections.default()
    xs = (np.arange(1600) - 799.5) * 9.0
    xx, yy = np.meshgrid(xs, xs)
    deviation = gaussian_area_deviation(imp.input_beam(2500.0).intensity(xx, yy), xs, xs)
    assert deviation == pytest.approx(0.07, abs=0.002)
    assert imp.slm_bit_depth == 8
    none = BenchImperfections.none()
    assert none.input_beam(2500.0).is_gaussian and none.rin_per_rthz == 0 and none.power_drift_rms == 0


def test_default_rin_gives_the_papers_snr_after_its_smoothing():
    """Paper Sec. 3.1: SNR 42 after the 5th-order 50 Hz Butterworth at fs = 100 kHz."""
    imp = BenchImperfections.default()
    assert imp.detector_noise == DetectorNoise.named("default")  # the bench's detector is the documented one
    det = Photodetector(imp.detector_noise, np.random.default_rng(5), gain_v_per_w=BenchOptics().gain_v_per_w)
    fs = 100e3
    t = np.arange(int(2 * fs)) / fs
    v = det.volts(np.full(t.size, 50e-6), t, fs) - BenchOptics().dark_v
    smooth = signal.sosfiltfilt(signal.butter(5, 50.0, fs=fs, output="sos"), v)[20_000:-20_000]
    snr = smooth.mean() / smooth.std()
    assert 30 < snr < 55  # 42 ± the drift's and the estimate's own scatter


def test_drift_is_one_over_f_ish():
    drift = OneOverFDrift(0.01, np.random.default_rng(2))
    t = np.arange(0, 400.0, 1e-3)
    x = np.concatenate([drift.values(t[i : i + 40_000]) for i in range(0, t.size, 40_000)])
    f, p = signal.welch(x, fs=1000.0, nperseg=2**16)
    low = p[(f > 0.01) & (f < 0.03)].mean()
    high = p[(f > 1.0) & (f < 3.0)].mean()
    assert 20 < low / high < 500  # about 100 for 1/f over two decades
    assert 0.003 < x.std() < 0.02


def test_bench_daq_refuses_what_it_cannot_do(ideal_bench):
    daq = ideal_bench.daq
    with pytest.raises(DaqConfigError, match="1e\\+06|1000000"):
        daq.configure(1e6, 5.0)
    with pytest.raises(DaqConfigError, match="±3"):
        daq.configure(1e5, 3.0)


def test_paced_bench_keeps_real_time():
    with VirtualBench(BenchImperfections.none(), rng=np.random.default_rng(1), paced=True) as bench:
        bench.show_hologram(hologram(bench))
        video = held_video(omega=655.0)  # 80 frames at 60 Hz: 1.33 s
        bench.upload(video)
        sim0, wall0 = bench.clock.now(), time.monotonic()
        bench.record(video, AcquisitionSettings(rate_hz=20_000.0, dark_s=0.05))
        sim, wall = bench.clock.now() - sim0, time.monotonic() - wall0
    assert sim > 1.3
    assert wall >= 0.95 * sim
    assert wall < sim + 3.0


class _FakeDmd:
    """Stands in for the LightCrafter: the hardware rig only opens and closes it here."""

    def open(self):
        pass

    def close(self):
        pass


class _FakePort:
    """A video port that 'plays' a video by sleeping one VSYNC per video frame and reports the
    flip times, as QtVideoPort does."""

    vsync_s = 1 / 60

    def __init__(self):
        self.flips = None

    def open(self):
        pass

    def close(self):
        pass

    def play(self, video):
        flips = []
        for _ in range(video.n_video_frames):
            flips.append(time.monotonic())
            time.sleep(self.vsync_s * video.playback.vsyncs_per_video_frame)
        self.flips = np.array(flips)
        return types.SimpleNamespace(flip_s=self.flips, vsync_s=self.vsync_s)


def test_the_hardware_rig_times_frames_like_the_virtual_bench():
    """HardwareRig.record through a real DAQ driver (the registry's bench DAQ, paced) and a
    port reporting flip times: frame k starts one VSYNC of DMD latency after its flip, on the
    DAQ's time axis, exactly as frame_timing says — the function the virtual bench uses."""
    from angvel.drivers.bench import BenchDaq, HardwareRig
    from angvel.drivers.bench.timing import frame_timing

    video = held_video(omega=655.0, hold_s=1 / 60)  # 80 frames, one per VSYNC: 1.33 s
    port = _FakePort()
    rig = HardwareRig(None, _FakeDmd(), port, BenchDaq(seed=0, imperfections="none", paced=True))
    try:
        rec = rig.record(video, AcquisitionSettings(rate_hz=20_000.0, range_v=1.0, dark_s=0.05))
    finally:
        rig.close()
    starts = rec.frame_start_s
    assert starts.size == video.n_binary_frames and rec.frame_duration_s == pytest.approx(1 / 60)
    # the same frame times as frame_timing on the flips, whatever the host's t0 was
    t0 = port.flips[0] + DMD_LATENCY_VSYNCS * port.vsync_s - starts[0]
    expected = frame_timing(video, (port.flips - t0) / port.vsync_s, port.vsync_s)
    np.testing.assert_allclose(starts, expected.start_s, atol=1e-9)
    assert 0.0 < rec.dark_before_s[1] < starts[0] and rec.dark_after_s[0] == pytest.approx(expected.end_s)
    assert rec.samples.size > 0 and rec.lost_samples == 0
