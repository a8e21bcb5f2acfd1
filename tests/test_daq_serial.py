"""The serial DAQ driver against the simulated device on a real pseudo-terminal.

Every comparison is against an independent FlowStream drawn from the same seed: what the
host receives must be, sample for sample and bit for bit, what the device sent, and what is
missing must be exactly what the device's fault log says it destroyed.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from angvel.drivers.daq import DaqState, create_driver
from angvel.drivers.daq.base import DaqBlock
from angvel.drivers.daq.errors import (
    DaqCommandError,
    DaqConfigError,
    DaqDisconnectedError,
    DaqIdentityError,
    DaqLinkError,
    DaqPortBusyError,
    DaqPortError,
    DaqStateError,
)
from angvel.drivers.daq.serial_driver import SerialDaqDriver
from angvel.drivers.daq.sim.core import FaultPlan
from angvel.drivers.daq.sim.pty import ForeignDevice, PtyDevice, SimulatedSerialDaq
from angvel.instrument.errors import AngvelError, ParameterError
from angvel.instrument.sim.stream import FlowStream

SEED = 11
RATE = 100_000.0
FRAME = 256
DEADLINE_S = 20.0  # generous: a loaded 2-core machine


def pty_fds() -> set[str]:
    out = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith(("/dev/pts", "/dev/ptmx")):
            out.add(f"{fd}:{target}")
    return out


@pytest.fixture(autouse=True)
def no_leaks():
    threads, fds = set(threading.enumerate()), pty_fds()
    yield
    extra = [t for t in threading.enumerate() if t not in threads]
    for t in extra:
        t.join(5.0)
    assert not [t for t in extra if t.is_alive()], "threads left running"
    assert pty_fds() <= fds, "pseudo-terminals left open"


@pytest.fixture
def devices(paper_scene):
    made: list[PtyDevice] = []

    def make(scene=None, seed=SEED, paced=False, **kw) -> SimulatedSerialDaq:
        dev = SimulatedSerialDaq(scene or paper_scene, np.random.default_rng(seed), paced=paced, **kw)
        made.append(dev)
        return dev

    yield make
    for dev in made:
        dev.close()


@pytest.fixture
def drivers(devices):
    made: list[SerialDaqDriver] = []

    def make(url: str, **kw) -> SerialDaqDriver:
        d = SerialDaqDriver(url, **kw)
        made.append(d)
        return d

    yield make
    for d in made:
        d.close()


def reference(scene, n: int, seed: int = SEED, start: int = 0) -> np.ndarray:
    """What the device sends in F32: the flow from the same seed, rounded to float32."""
    flow = FlowStream(scene.with_fs(RATE), np.random.default_rng(seed))
    flow.read(start)
    return flow.read(n).astype(np.float32).astype(np.float64)


def read_until(daq, stop_index: int) -> list[DaqBlock]:
    blocks = []
    deadline = time.monotonic() + DEADLINE_S
    while daq.next_index < stop_index:
        assert time.monotonic() < deadline, f"stream stalled at {daq.next_index}"
        block = daq.read(timeout_s=1.0)
        if block is not None:
            blocks.append(block)
    return blocks


def frame_ranges(frames) -> list[tuple[int, int]]:
    """Sample ranges of whole frames, adjacent frames merged."""
    out: list[tuple[int, int]] = []
    for k in sorted(frames):
        if out and out[-1][1] == k * FRAME:
            out[-1] = (out[-1][0], (k + 1) * FRAME)
        else:
            out.append((k * FRAME, (k + 1) * FRAME))
    return out


def check_against(blocks: list[DaqBlock], ref: np.ndarray, destroyed: list[tuple[int, int]]) -> None:
    """Every sample received is the reference sample at its index; the lost ranges reported
    are exactly the destroyed ones; nothing else is missing."""
    end = blocks[-1].stop_index
    received = np.zeros(end, bool)
    for b in blocks:
        assert np.array_equal(b.samples, ref[b.first_index : b.stop_index]), f"block at {b.first_index}"
        received[b.first_index : b.stop_index] = True
    reported = [(r.start, r.stop) for b in blocks for r in b.lost]
    expected = [(a, b) for a, b in destroyed if a < end]
    assert reported == expected
    edges = np.flatnonzero(np.diff(np.r_[0, (~received).astype(np.int8), 0]))
    assert list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True)) == expected


def test_stream_is_bit_exact_and_commands_are_byte_exact(devices, drivers, paper_scene):
    dev = devices()
    daq = drivers(dev.port)
    ident = daq.open()
    assert (ident.vendor, ident.model, ident.serial_number) == ("angvel", "SIM-DAQ-1", "SIM0001")
    assert daq.configure(RATE, 10.0, 0).rate_hz == RATE
    daq.start()
    blocks = read_until(daq, 100_000)
    daq.stop()
    ref = reference(paper_scene, blocks[-1].stop_index)
    check_against(blocks, ref, [])
    assert blocks[0].first_index == 0 and all(b.samples.dtype == np.float64 for b in blocks)
    assert np.all(np.diff([b.timestamp for b in blocks]) >= 0)
    assert daq.stats.lost_samples == 0 and daq.stats.received_samples == blocks[-1].stop_index
    assert dev.core.commands == [
        "IDN?",
        "STOP",
        "CAP?",
        "FORMAT F32",
        "RATE 100000",
        "RANGE 10",
        "CHAN 0",
        "START",
        "STOP",
    ]
    assert daq.state == DaqState.CONFIGURED


def test_corruption_loses_exactly_the_corrupted_frames(devices, drivers, paper_scene):
    rng = np.random.default_rng(5)
    corrupt = frozenset(rng.choice(np.arange(1, 150), 25, replace=False).tolist())
    garbage = {int(k): int(rng.integers(1, 300)) for k in rng.choice(np.arange(1, 150), 10, replace=False)}
    plan = FaultPlan(corrupt=corrupt, garbage_before=garbage)
    dev = devices(faults=plan, fault_rng=np.random.default_rng(6))
    daq = drivers(dev.port)
    daq.open()
    daq.configure(RATE, 10.0)
    daq.start()
    blocks = read_until(daq, 160 * FRAME)
    destroyed = dev.destroyed(0)
    assert destroyed == frame_ranges(corrupt)
    check_against(blocks, reference(paper_scene, blocks[-1].stop_index), destroyed)
    assert daq.stats.lost_samples == 25 * FRAME
    stats = daq.link.parser.stats
    assert stats.garbage_bytes >= sum(garbage.values())
    assert stats.crc_errors + stats.header_errors > 0


def test_dropped_frames_are_exact_lost_ranges(devices, drivers, paper_scene):
    drop = frozenset({0, 3, 4, 5, 50, 99, 100})
    dev = devices(faults=FaultPlan(drop=drop))
    daq = drivers(dev.port)
    daq.open()
    daq.configure(RATE, 10.0)
    daq.start()
    blocks = read_until(daq, 120 * FRAME)
    expected = [(0, FRAME), (3 * FRAME, 6 * FRAME), (50 * FRAME, 51 * FRAME), (99 * FRAME, 101 * FRAME)]
    assert frame_ranges(drop) == expected
    assert dev.destroyed(0) == expected
    assert [(r.start, r.stop) for r in daq.stats.recent_lost] == expected
    check_against(blocks, reference(paper_scene, blocks[-1].stop_index), expected)


def test_i16_codes_are_converted_exactly(devices, drivers, paper_scene):
    scene = paper_scene.with_detector(gain=0.005, noise_std=0.01)
    dev = devices(scene=scene)
    daq = drivers(dev.port, sample_format="i16")
    daq.open()
    daq.configure(RATE, 5.0)
    daq.start()
    blocks = read_until(daq, 30_000)
    lsb = 5.0 / 32768
    volts = FlowStream(scene.with_fs(RATE), np.random.default_rng(SEED)).read(blocks[-1].stop_index)
    ref = np.clip(np.rint(volts / lsb), -32768, 32767) * lsb
    check_against(blocks, ref, [])
    assert "FORMAT I16" in dev.core.commands and "RANGE 5" in dev.core.commands


def test_a_stall_delays_but_loses_nothing(devices, drivers, paper_scene):
    dev = devices(faults=FaultPlan(stall_before={100: 0.8}))  # after the first FIFO fill
    daq = drivers(dev.port)
    daq.open()
    daq.configure(RATE, 10.0)
    daq.start()
    blocks, silent = [], 0
    deadline = time.monotonic() + DEADLINE_S
    while daq.next_index < 150 * FRAME and time.monotonic() < deadline:
        block = daq.read(timeout_s=0.1)
        if block is None:
            silent += 1
        else:
            blocks.append(block)
    assert daq.next_index >= 150 * FRAME, "the stream did not come back after the stall"
    assert silent >= 1  # the device went quiet for 0.8 s
    check_against(blocks, reference(paper_scene, blocks[-1].stop_index), [])


def test_paced_device_overflow_is_reported_exactly(devices, drivers, paper_scene):
    """Real-time pacing: a stall longer than the device FIFO loses frames, exactly as logged."""
    dev = devices(paced=True, fifo_frames=8, faults=FaultPlan(stall_before={20: 0.3}))
    daq = drivers(dev.port)
    daq.open()
    daq.configure(RATE, 10.0)
    daq.start()
    t0 = time.monotonic()
    blocks = read_until(daq, 200 * FRAME)
    elapsed = time.monotonic() - t0
    assert elapsed > 0.8 * 200 * FRAME / RATE  # paced: not faster than real time
    destroyed = dev.destroyed(0)
    assert sum(b - a for a, b in destroyed) >= 100 * FRAME  # a 0.3 s stall overflows an 8-frame FIFO
    assert {f.kind for f in dev.fault_log if f.destroys} == {"overflow"}
    check_against(blocks, reference(paper_scene, blocks[-1].stop_index), destroyed)


def test_disconnect_is_our_error_and_reconnect_resumes(devices, drivers, paper_scene, tmp_path: Path):
    link = tmp_path / "ttyDAQ0"
    # frame 100 lies beyond what a pty buffers (~100 kB > 68 kB), so the unplug comes while the
    # driver is reading, never before it has seen the reply to START
    dev = devices(link_path=link, faults=FaultPlan(disconnect_after=100))
    daq = drivers(str(link))
    daq.open()
    daq.configure(RATE, 10.0)
    daq.start()
    blocks = []
    with pytest.raises(DaqDisconnectedError) as info:
        deadline = time.monotonic() + DEADLINE_S
        while time.monotonic() < deadline:
            block = daq.read(timeout_s=1.0)
            if block is not None:
                blocks.append(block)
    assert isinstance(info.value, DaqLinkError) and isinstance(info.value, AngvelError)
    assert str(link) in str(info.value)
    assert daq.state == DaqState.FAILED and not dev.connected and not link.exists()
    assert blocks and blocks[-1].stop_index <= 101 * FRAME
    check_against(blocks, reference(paper_scene, blocks[-1].stop_index), [])
    with pytest.raises(DaqStateError, match="reconnect"):
        daq.read()

    # while the device stays away, every attempt fails, with backoff
    t0 = time.monotonic()
    with pytest.raises(DaqDisconnectedError, match="after 3 attempts"):
        daq.reconnect(attempts=3, first_delay_s=0.05, max_delay_s=0.1)
    assert time.monotonic() - t0 >= 0.05 + 0.1 - 0.01
    assert daq.state == DaqState.FAILED

    resume_at = daq.next_index
    dev.replug()
    assert daq.reconnect(attempts=3, first_delay_s=0.05) == 1
    assert daq.state == DaqState.RUNNING
    after = read_until(daq, resume_at + 20 * FRAME)
    assert after[0].resumed and after[0].first_index == resume_at and not after[0].lost
    assert not any(b.resumed for b in after[1:])
    session = dev.sessions[1]
    ref = reference(paper_scene, after[-1].stop_index - resume_at, start=session.world_start)
    shifted = [DaqBlock(b.first_index - resume_at, b.samples, b.timestamp, b.lost) for b in after]
    check_against(shifted, ref, [])
    # the device rebooted with its power-up settings: the driver configured it again
    assert dev.core.commands[-5:] == ["FORMAT F32", "RATE 100000", "RANGE 10", "CHAN 0", "START"]


def test_reconnect_waits_for_a_device_that_comes_back(devices, drivers, tmp_path: Path):
    link = tmp_path / "ttyDAQ1"
    devices(link_path=link, faults=FaultPlan(disconnect_after=100, reconnect_after_s=0.4))
    daq = drivers(str(link))
    daq.open()
    daq.configure(RATE, 10.0)
    daq.start()
    with pytest.raises(DaqDisconnectedError):
        read_until(daq, 10**9)
    attempt = daq.reconnect(attempts=30, first_delay_s=0.05, max_delay_s=0.4)
    assert attempt >= 1 and daq.state == DaqState.RUNNING and daq.stats.reconnects == 1
    block = daq.read(timeout_s=5.0)
    assert block is not None and block.resumed


def test_garbage_answer_to_identify(drivers):
    with PtyDevice(ForeignDevice(b"Hello from Arduino! type 'help'\r\n")) as dev:
        daq = drivers(dev.port, command_timeout_s=1.0)
        with pytest.raises(DaqIdentityError, match="Hello from Arduino") as info:
            daq.open()
        assert dev.port in str(info.value) and "IDN?" in str(info.value)
        assert daq.state == DaqState.CLOSED
        with pytest.raises(DaqIdentityError):  # the port was released: same error, not "busy"
            daq.open()


def test_silent_device(drivers):
    with PtyDevice(ForeignDevice(b"")) as dev:
        daq = drivers(dev.port, command_timeout_s=0.3)
        with pytest.raises(DaqIdentityError, match="no answer to 'IDN\\?' within 0.3 s"):
            daq.open()


def test_device_of_another_kind(devices, drivers):
    dev = devices(idn_reply="OK IDN SCPI,Keysight,34465A,MY123,A.03")
    with pytest.raises(DaqIdentityError, match="'SCPI,Keysight,34465A,MY123,A.03'"):
        drivers(dev.port).open()


def test_impossible_settings_are_refused_naming_the_value(devices, drivers):
    dev = devices()
    daq = drivers(dev.port)
    daq.open()
    with pytest.raises(DaqConfigError, match=r"sample rate 1000000 Hz is outside .*100 to 250000 Hz"):
        daq.configure(1e6, 10.0)
    with pytest.raises(DaqConfigError, match=r"±3 V is not offered .*±10, ±5, ±1, ±0.2"):
        daq.configure(RATE, 3.0)
    with pytest.raises(DaqConfigError, match="channel 9"):
        daq.configure(RATE, 10.0, 9)
    with pytest.raises(ParameterError, match="rate_hz"):
        daq.configure(float("nan"), 10.0)
    with pytest.raises(ParameterError, match="'fast'"):
        daq.configure("fast", 10.0)  # type: ignore[arg-type]
    assert daq.state == DaqState.OPEN
    # the device refuses on its own too, naming the value
    with pytest.raises(DaqCommandError, match="300000 Hz is outside"):
        daq.link.command("RATE 300000")
    assert daq.configure(250_000.0, 0.2, 7).rate_hz == 250_000.0


def test_missing_port():
    with pytest.raises(DaqPortError, match="'/dev/angvel-no-such-port' does not exist"):
        SerialDaqDriver("/dev/angvel-no-such-port").open()


def test_busy_port(devices, drivers):
    dev = devices()
    first = drivers(dev.port)
    first.open()
    with pytest.raises(DaqPortBusyError, match=dev.port):
        drivers(dev.port).open()
    first.configure(RATE, 10.0)
    first.start()
    assert first.read(timeout_s=5.0) is not None


def test_state_machine_refuses_out_of_order_calls(devices, drivers):
    dev = devices()
    daq = drivers(dev.port)
    with pytest.raises(DaqStateError, match="closed"):
        daq.configure(RATE, 10.0)
    daq.open()
    with pytest.raises(DaqStateError, match="start\\(\\) needs state configured"):
        daq.start()
    with pytest.raises(DaqStateError):
        daq.read()
    daq.configure(RATE, 10.0)
    daq.start()
    with pytest.raises(DaqStateError):
        daq.configure(RATE, 10.0)
    with pytest.raises(DaqStateError):
        daq.open()
    daq.stop()
    daq.start()  # a new run: the index starts at 0 again
    block = daq.read(timeout_s=5.0)
    assert block is not None and block.first_index == 0
    daq.close()
    daq.close()
    assert daq.state == DaqState.CLOSED


def test_sim_serial_from_the_registry(quiet_paper_scene):
    daq = create_driver("sim-serial", seed=5, paced=False, noise=False)
    try:
        daq.open()
        daq.configure(RATE, 10.0)
        daq.start()
        blocks = read_until(daq, 20_000)
        daq.stop()
    finally:
        daq.close()
    flow = FlowStream(quiet_paper_scene.with_fs(RATE), np.random.default_rng(5))
    check_against(blocks, flow.read(blocks[-1].stop_index).astype(np.float32).astype(np.float64), [])


def test_a_disconnect_the_source_recovers_from_is_one_warning_line(devices, drivers, tmp_path: Path, caplog):
    """The acquisition thread loses the link and reconnects: the log says so in one warning
    line with the exception's message (no traceback above DEBUG); the stack stays at DEBUG."""
    import logging

    from angvel.instrument.acquire.ring import RingBuffer
    from angvel.instrument.acquire.source import DaqSettings, DaqSource, ReconnectPolicy
    from angvel.instrument.acquire.state import RunState

    link = tmp_path / "ttyDAQ2"
    devices(link_path=link, faults=FaultPlan(disconnect_after=100, reconnect_after_s=0.3))
    ring = RingBuffer(1 << 16)
    src = DaqSource(drivers(str(link)), ring, DaqSettings(RATE, 10.0), max_samples=130 * FRAME,
                    reconnect=ReconnectPolicy(attempts=40, first_delay_s=0.05, max_delay_s=0.2))
    caplog.set_level(logging.DEBUG)
    src.open()
    src.start()
    assert src.join(DEADLINE_S)
    assert src.state is RunState.STOPPED and src.error is None
    assert src.stats.reconnects == 1 and ring.head == 130 * FRAME
    loud = [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(loud) == 1, [r.getMessage() for r in loud]
    (line,) = loud
    assert line.levelno == logging.WARNING and line.exc_info is None
    assert str(link) in line.getMessage() and "reconnecting" in line.getMessage()
    assert "\n" not in line.getMessage()
    assert all(r.exc_info is None for r in caplog.records if r.levelno > logging.DEBUG)
    assert any(r.levelno == logging.DEBUG and r.exc_info for r in caplog.records)
    assert any(r.levelno == logging.INFO and "reconnected on attempt" in r.getMessage() for r in caplog.records)


def test_a_table_option_for_a_driver_that_takes_none_is_our_error_naming_the_key():
    with pytest.raises(ParameterError, match=r"daq\.options\.url: DAQ driver 'serial' takes no table for option 'url'"):
        SerialDaqDriver.table_option("url", {"path": "/dev/ttyACM0"}, "daq.options.url")

    from angvel.instrument.acquire.errors import RigConfigError
    from angvel.instrument.acquire.rig import rig_from_dict

    with pytest.raises(RigConfigError, match=r"takes no table for option 'url'"):
        rig_from_dict({"daq": {"driver": "serial", "options": {"url": {"path": "/dev/ttyACM0"}}}})
