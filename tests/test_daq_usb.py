"""The USB bulk DAQ driver through pyusb's real ``usb.core``, against a tiny simulated backend."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from angvel.drivers.daq import DaqState
from angvel.drivers.daq.base import DaqBlock
from angvel.drivers.daq.errors import DaqDisconnectedError, DaqPortBusyError, DaqPortError
from angvel.drivers.daq.sim.core import FaultPlan, SimDaqCore
from angvel.drivers.daq.sim.usb import SimUsbBackend
from angvel.drivers.daq.usb_bulk import UsbBulkDaqDriver
from angvel.instrument.sim.stream import FlowStream

SEED = 23
RATE = 100_000.0
FRAME = 256


@pytest.fixture(autouse=True)
def no_leaked_threads():
    before = set(threading.enumerate())
    yield
    assert not [t for t in threading.enumerate() if t not in before and t.is_alive()]


@pytest.fixture
def drivers():
    made: list[UsbBulkDaqDriver] = []

    def make(backend: SimUsbBackend, **kw) -> UsbBulkDaqDriver:
        d = UsbBulkDaqDriver(backend=backend, **kw)
        made.append(d)
        return d

    yield make
    for d in made:
        d.close()


def backend_for(scene, **kw) -> SimUsbBackend:
    return SimUsbBackend(SimDaqCore(scene, np.random.default_rng(SEED), paced=False, **kw))


def read_until(daq, stop_index: int) -> list[DaqBlock]:
    blocks, deadline = [], time.monotonic() + 20.0
    while daq.next_index < stop_index:
        assert time.monotonic() < deadline
        block = daq.read(timeout_s=1.0)
        if block is not None:
            blocks.append(block)
    return blocks


def reference(scene, n: int, start: int = 0) -> np.ndarray:
    flow = FlowStream(scene.with_fs(RATE), np.random.default_rng(SEED))
    flow.read(start)
    return flow.read(n).astype(np.float32).astype(np.float64)


def test_bulk_stream_with_faults_is_exact(drivers, paper_scene):
    plan = FaultPlan(corrupt=frozenset({2, 7, 8, 40}), drop=frozenset({20, 21}), garbage_before={30: 77})
    backend = backend_for(paper_scene, faults=plan, fault_rng=np.random.default_rng(1))
    daq = drivers(backend)
    ident = daq.open()
    assert ident.model == "SIM-DAQ-1" and "1209:0001" in ident.port
    daq.configure(RATE, 10.0)
    daq.start()
    blocks = read_until(daq, 60 * FRAME)
    daq.stop()
    expected = [
        (2 * FRAME, 3 * FRAME),
        (7 * FRAME, 9 * FRAME),
        (20 * FRAME, 22 * FRAME),
        (40 * FRAME, 41 * FRAME),
    ]
    assert backend.core.destroyed(0) == expected
    assert [(r.start, r.stop) for b in blocks for r in b.lost] == expected
    ref = reference(paper_scene, blocks[-1].stop_index)
    got = np.full(blocks[-1].stop_index, np.nan)
    for b in blocks:
        got[b.first_index : b.stop_index] = b.samples
    keep = np.ones(got.size, bool)
    for a, b in expected:
        keep[a:b] = False
    assert np.array_equal(got[keep], ref[keep]) and np.all(np.isnan(got[~keep]))
    assert backend.core.commands[-1] == "STOP"


def test_device_not_found_names_the_ids(drivers, paper_scene):
    backend = backend_for(paper_scene)
    with pytest.raises(DaqPortError, match="1209:beef not found"):
        drivers(backend, product_id=0xBEEF).open()
    with pytest.raises(DaqPortError, match="s/n NOPE not found"):
        drivers(backend, serial_number="NOPE").open()
    assert drivers(backend, serial_number="SIM0001").open().serial_number == "SIM0001"


def test_second_claim_is_busy(drivers, paper_scene):
    backend = backend_for(paper_scene)
    drivers(backend).open()
    with pytest.raises(DaqPortBusyError, match="claimed by another program"):
        drivers(backend).open()


def test_unplug_is_our_error_and_reconnect_resumes(drivers, paper_scene):
    backend = backend_for(paper_scene, faults=FaultPlan(disconnect_after=10, reconnect_after_s=0.2))
    daq = drivers(backend)
    daq.open()
    daq.configure(RATE, 10.0)
    daq.start()
    with pytest.raises(DaqDisconnectedError, match="No such device"):
        read_until(daq, 10**9)
    assert daq.state == DaqState.FAILED
    resume_at = daq.next_index
    assert resume_at == 11 * FRAME  # nothing was in flight: every frame sent arrived
    daq.reconnect(attempts=20, first_delay_s=0.05, max_delay_s=0.2)
    after = read_until(daq, resume_at + 10 * FRAME)
    assert after[0].resumed and after[0].first_index == resume_at
    world = backend.core.sessions[1].world_start
    ref = reference(paper_scene, after[-1].stop_index - resume_at, start=world)
    got = np.concatenate([b.samples for b in after])
    assert np.array_equal(got, ref)
