"""The fast simulated DAQ (SIM-DAQ-2, ≤ 2 MS/s) and a replayed stream, through the real serial
driver on a pseudo-terminal: what the host receives is the file, sample for sample."""

from __future__ import annotations

import time

import numpy as np
import pytest

from angvel.drivers.daq import create_driver
from angvel.drivers.daq.errors import DaqCommandError, DaqConfigError
from angvel.drivers.daq.serial_driver import SerialDaqDriver
from angvel.drivers.daq.sim.pty import SimulatedSerialDaq
from angvel.drivers.daq.sim.replay import ReplayStream, write_replay
from angvel.instrument.errors import ParameterError
from angvel.instrument.sim.scene import load_scene
from angvel.instrument.sim.stream import FlowStream

DEADLINE_S = 20.0


def _read(daq, n: int) -> np.ndarray:
    out, deadline = [], time.monotonic() + DEADLINE_S
    while daq.next_index < n:
        assert time.monotonic() < deadline, f"stream stalled at {daq.next_index}"
        block = daq.read(timeout_s=1.0)
        if block is not None:
            assert not block.lost
            out.append(block.samples)
    return np.concatenate(out)


def test_a_replayed_1ms_stream_arrives_sample_for_sample(tmp_path):
    scene = load_scene("paper-1ms")
    flow = FlowStream(scene, np.random.default_rng(4))
    path = write_replay(tmp_path / "r.npy", 300_000, flow.read, block=70_000)
    ref = np.load(path).astype(np.float64)
    assert np.array_equal(ref, FlowStream(scene, np.random.default_rng(4)).read(300_000).astype(np.float32))
    dev = SimulatedSerialDaq(None, np.random.default_rng(0), paced=False, frame_samples=4096, daq_model="SIM-DAQ-2",
                             replay=path, replay_fs_hz=1e6)
    daq = SerialDaqDriver(dev.port)
    try:
        ident = daq.open()
        assert ident.model == "SIM-DAQ-2"
        assert daq.configure(1e6, 10.0, 0).rate_hz == 1e6
        daq.start()
        got = _read(daq, 700_000)  # more than the file: it starts again from its first sample
        daq.stop()
    finally:
        daq.close()
        dev.close()
    assert np.array_equal(got[:300_000], ref) and np.array_equal(got[300_000:600_000], ref)
    assert np.array_equal(got[600_000:700_000], ref[:100_000])


def test_start_at_another_rate_than_the_replay_is_refused(tmp_path):
    path = write_replay(tmp_path / "r.npy", 5000, lambda n: np.zeros(n))
    dev = SimulatedSerialDaq(None, np.random.default_rng(0), paced=False, daq_model="SIM-DAQ-2", replay=path,
                             replay_fs_hz=1e6)
    daq = SerialDaqDriver(dev.port)
    try:
        daq.open()
        daq.configure(500_000.0, 10.0, 0)
        with pytest.raises(DaqCommandError, match=r"sampled at 1e\+06 Hz, not at the RATE 500000 Hz"):
            daq.start()
    finally:
        daq.close()
        dev.close()


def test_the_fast_model_and_its_limits():
    dev = SimulatedSerialDaq(load_scene("paper"), np.random.default_rng(0), paced=False, daq_model="SIM-DAQ-2")
    daq = SerialDaqDriver(dev.port)
    try:
        daq.open()
        assert daq.configure(2e6, 0.1, 15).rate_hz == 2e6  # the top of every range
        with pytest.raises(DaqConfigError, match=r"outside .*100 to 2000000 Hz"):
            daq.configure(2.5e6, 10.0)
    finally:
        daq.close()
        dev.close()
    with pytest.raises(ParameterError, match="daq_model"):
        SimulatedSerialDaq(load_scene("paper"), np.random.default_rng(0), daq_model="SIM-DAQ-9")


def test_the_virtual_driver_picks_the_device_that_reaches_the_scene_rate(tmp_path):
    fast = create_driver("sim-serial", scene="paper-1ms", paced=False)
    slow = create_driver("sim-serial", scene="paper", paced=False)
    try:
        assert fast.open().model == "SIM-DAQ-2" and slow.open().model == "SIM-DAQ-1"
    finally:
        fast.close()
        slow.close()
    with pytest.raises(DaqConfigError, match="daq_model"):
        create_driver("sim-serial", daq_model="fast")
    bad = create_driver("sim-serial", replay=str(tmp_path / "missing.npy"))
    with pytest.raises(DaqConfigError, match="does not exist"):
        bad.open()
    bad.close()


def test_a_replay_file_must_be_a_1d_float_array(tmp_path):
    for name, value in (("a.npy", np.zeros((3, 3))), ("b.npy", np.arange(5)), ("c.npy", np.zeros(0))):
        np.save(tmp_path / name, value)
        with pytest.raises(ParameterError, match="non-empty 1-D float"):
            ReplayStream(tmp_path / name, 1e6)
    (tmp_path / "d.npy").write_bytes(b"not numpy")
    with pytest.raises(ParameterError, match="not a .npy"):
        ReplayStream(tmp_path / "d.npy", 1e6)
    for fs in (0.0, -1.0, float("nan"), True):
        with pytest.raises(ParameterError, match="replay_fs_hz"):
            ReplayStream(tmp_path / "a.npy", fs)
    with pytest.raises(ParameterError, match="n_samples"):
        write_replay(tmp_path / "e.npy", 0, np.zeros)
