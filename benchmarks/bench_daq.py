"""Serial DAQ throughput: the free-running sample rate the serial driver sustains over a pty.

    python benchmarks/bench_daq.py [--seconds 2] [--same-process]

The simulated device (paper scene, free-running: it sends as fast as the host takes frames)
runs in a child process by default, so it does not share the driver's GIL; the driver reads
blocks for ``--seconds`` after a short warm-up. Prints a table of samples/s and MB/s per sample
format and frame size, with lost samples (which must be 0: free-running never overflows).
The paper samples at 100 kS/s. Not part of the test suite (timings on shared machines vary).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time
from multiprocessing.connection import Connection

import numpy as np

from angvel.drivers.daq.protocol import CRC_LEN, HEADER_LEN
from angvel.drivers.daq.serial_driver import SerialDaqDriver
from angvel.drivers.daq.sim.pty import SimulatedSerialDaq
from angvel.instrument.sim.scene import load_scene

CASES = (("f32", 256), ("f32", 1024), ("f32", 4096), ("i16", 256), ("i16", 4096))


def serve(frame_samples: int, conn: Connection) -> None:
    """Child process: run one free-running simulated DAQ until told to stop."""
    with SimulatedSerialDaq(
        load_scene("paper"), np.random.default_rng(0), paced=False, frame_samples=frame_samples
    ) as dev:
        conn.send(dev.port)
        conn.recv()


def measure(port: str, sample_format: str, seconds: float) -> tuple[float, int, int]:
    """(samples/s, samples, lost) read by the serial driver from ``port``."""
    with SerialDaqDriver(port, sample_format=sample_format) as daq:
        daq.configure(100_000.0, 10.0)
        daq.start()
        warm = time.perf_counter() + 0.3
        while time.perf_counter() < warm:
            daq.read(2.0)
        n0, t0 = daq.stats.received_samples, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            daq.read(2.0)
        n, dt = daq.stats.received_samples - n0, time.perf_counter() - t0
        lost = daq.stats.lost_samples
        daq.stop()
    return n / dt, n, lost


def main() -> None:
    """Run every case and print the table."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--same-process", action="store_true", help="run the device as a thread here")
    args = ap.parse_args()
    print(f"{'format':>6} {'frame':>6} {'kS/s':>9} {'MB/s':>7} {'x 100 kS/s':>10} {'lost':>5}")
    for fmt, frame in CASES:
        bytes_per_sample = (2 if fmt == "i16" else 4) + (HEADER_LEN + CRC_LEN) / frame
        if args.same_process:
            with SimulatedSerialDaq(
                load_scene("paper"), np.random.default_rng(0), paced=False, frame_samples=frame
            ) as dev:
                rate, _, lost = measure(dev.port, fmt, args.seconds)
        else:
            ctx = mp.get_context("fork")
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=serve, args=(frame, child))
            proc.start()
            try:
                rate, _, lost = measure(parent.recv(), fmt, args.seconds)
            finally:
                parent.send("stop")
                proc.join(10)
        print(
            f"{fmt:>6} {frame:>6} {rate / 1e3:9.0f} {rate * bytes_per_sample / 1e6:7.2f} "
            f"{rate / 100_000:10.1f} {lost:5d}"
        )


if __name__ == "__main__":
    main()
