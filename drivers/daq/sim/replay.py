"""A pre-generated stream for a simulated DAQ to send: samples read from a file instead of a
flow simulated while it streams.

At 1 MS/s the simulator's flow costs a core's tenth or more; a live-path benchmark on two
cores should measure the live path, so its device replays a stream written beforehand
(:func:`write_replay`, or any 1-D ``.npy`` of volts). The file is memory-mapped and read a
frame at a time: a replay of any length holds only the frame in RAM.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Callable

import numpy as np

from angvel.instrument.errors import ParameterError

log = logging.getLogger(__name__)


class ReplayStream:
    """The samples of ``path`` (a 1-D ``.npy`` of volts, float32 or float64) at ``fs_hz``,
    served in order by :meth:`read` (float64). At the end it starts again from the first
    sample (one log line each time: a burst cut by the seam is an artefact of the replay).

    Raises ParameterError for a file that does not exist, is not a 1-D real array, is empty,
    or a rate that is not finite and > 0."""

    def __init__(self, path: str | Path, fs_hz: float) -> None:
        self.path = Path(path)
        if not (isinstance(fs_hz, (int, float)) and not isinstance(fs_hz, bool) and math.isfinite(fs_hz) and fs_hz > 0):
            raise ParameterError(f"replay_fs_hz must be a finite rate > 0 Hz, got {fs_hz!r}")
        self.fs = float(fs_hz)
        if not self.path.is_file():
            raise ParameterError(f"replay file {str(self.path)!r} does not exist")
        try:
            self._x = np.load(self.path, mmap_mode="r")
        except (OSError, ValueError) as exc:
            raise ParameterError(f"replay file {str(self.path)!r} is not a .npy array: {exc}") from exc
        if self._x.ndim != 1 or self._x.dtype.kind != "f" or self._x.size == 0:
            raise ParameterError(f"replay file {str(self.path)!r} must hold a non-empty 1-D float array, "
                                 f"got shape {self._x.shape} of {self._x.dtype}")
        self.position = 0  # samples served so far
        self.passes = 0  # how many times the file was started again

    def read(self, n: int) -> np.ndarray:
        """The next ``n`` samples (V, float64)."""
        out = np.empty(n)
        k = 0
        size = self._x.size
        while k < n:
            i = (self.position + k) % size
            take = min(n - k, size - i)
            out[k : k + take] = self._x[i : i + take]
            k += take
            if i + take == size:
                self.passes += 1
                log.info("replay %s: end of the file after %d samples; starting again from its first sample",
                         self.path.name, self.position + k)
        self.position += n
        return out


def write_replay(path: str | Path, n_samples: int, make: Callable[[int], np.ndarray], block: int = 1 << 20) -> Path:
    """Write ``n_samples`` samples made by ``make(n)`` (called for blocks of at most ``block``
    samples, in order; e.g. a FlowStream's ``read``) to ``path`` as a float32 ``.npy``, a block
    at a time (never all in memory). Returns the path. Raises ParameterError for n_samples < 1."""
    if n_samples < 1:
        raise ParameterError(f"n_samples must be >= 1, got {n_samples}")
    path = Path(path)
    out = np.lib.format.open_memmap(path, mode="w+", dtype=np.float32, shape=(n_samples,))
    try:
        for a in range(0, n_samples, block):
            b = min(a + block, n_samples)
            out[a:b] = make(b - a)
        out.flush()
    finally:
        del out
    return path
