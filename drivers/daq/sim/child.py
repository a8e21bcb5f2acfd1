"""The simulated serial DAQ in a process of its own, as an external DAQ would be.

Benchmarks and the GUI's responsiveness test measure the live path, not the simulator: in a
child process the simulator's work (the flow, the beam, the frames) does not share the
measured process's GIL. The device opens its pty in the child and sends the port's path
back; :meth:`SimulatedDaqProcess.close` tells it to stop and waits for it.
"""

from __future__ import annotations

import multiprocessing
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from angvel.drivers.daq.errors import DaqError
from angvel.instrument.sim.scene import Scene

#: Longest wait for the child to open its pty, s (it imports numpy and scipy first).
START_TIMEOUT_S = 60.0


def _serve(scene: Scene, seed: int, options: dict[str, Any], conn: Connection) -> None:
    from angvel.drivers.daq.sim.pty import SimulatedSerialDaq

    with SimulatedSerialDaq(scene, np.random.default_rng(seed), **options) as dev:
        conn.send(dev.port)
        conn.recv()  # until told to stop (or the parent's end closes)


class SimulatedDaqProcess:
    """A :class:`~angvel.drivers.daq.sim.pty.SimulatedSerialDaq` streaming ``scene`` (flow seeded by
    ``seed``) in a spawned child process; ``options`` go to the device (``paced``,
    ``frame_samples``, ``faults``, …). :attr:`port`: the pty to open with the serial driver.
    A context manager. Raises DaqError if the child does not report its port within
    START_TIMEOUT_S (s) or ends first."""

    def __init__(self, scene: Scene, seed: int, **options: Any) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_serve, args=(scene, int(seed), options, child), daemon=True,
                                   name="angvel-sim-daq")
        self.process.start()
        child.close()
        if not self._conn.poll(START_TIMEOUT_S):
            self.close()
            raise DaqError(f"the simulated DAQ process did not open its port within {START_TIMEOUT_S:g} s")
        try:
            self.port: str = self._conn.recv()
        except EOFError:
            self.close()
            raise DaqError(f"the simulated DAQ process ended before opening its port "
                           f"(exit code {self.process.exitcode})") from None

    def close(self, timeout_s: float = 10.0) -> None:
        """Stop the device and wait up to ``timeout_s`` (s) for the child (killed after that)."""
        try:
            self._conn.send("stop")
        except (OSError, ValueError):
            pass
        self.process.join(timeout_s)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(1.0)
        self._conn.close()

    def __enter__(self) -> SimulatedDaqProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
