"""Writing one HDF5 recording file (layout: :mod:`angvel.instrument.acquire.h5layout`).

The file is opened for single-writer / multiple-reader access (SWMR, libver latest) so it
can be watched live; after a crash or ``kill -9`` it opens and holds everything up to the
last flush (the ``progress`` row says how much).

Writes go through :class:`GuardedFile` (h5py's ``fileobj`` driver). A write error (disk
full, I/O error) would leave the HDF5 library with dirty caches it can never write, unable
to close the file, and crashing the process when it tries again at exit. So after the first
failed write the guard drops every further write (reporting success): the recorder sees the
error and stops, the library closes cleanly, and the file on disk is exactly as the last
successful write left it — the state a crash leaves, which SWMR keeps readable.
"""

from __future__ import annotations

import io
import json
import logging
import math
import os
import re
import time
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from angvel.instrument import __version__
from angvel.instrument.acquire.errors import RecorderError
from angvel.instrument.acquire.h5layout import (
    DETECTOR_REASON_BYTES,
    ENCODINGS,
    FORMAT_NAME,
    FORMAT_VERSION,
    KIND_BYTES,
    RAW_CHUNK,
    REASON_BYTES,
    STATUS_CODES,
    TABLE_CHUNK,
    RunMetadata,
    bursts_dtype,
    fixed_text,
    lost_dtype,
    progress_dtype,
    results_dtype,
)
from angvel.instrument.acquire.results import LiveResult
from angvel.instrument.errors import ParameterError
from angvel.instrument.signal.detector import Burst

log = logging.getLogger(__name__)

#: HDF5 file signature (superblock at offset 0).
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
#: Superblock status flags (v3): file open for writing, open for SWMR writing.
_WRITE_ACCESS = 0x01
_SWMR_WRITE_ACCESS = 0x04


class GuardedFile(io.FileIO):
    """An unbuffered file for h5py's ``fileobj`` driver that survives a failed write.

    - The first write (or truncate) that fails is kept in :attr:`error`; from then on writes
      are dropped and reported as done, so the library can still close the file.
    - The library marks a file it writes in SWMR mode with the "SWMR writing" status flag but,
      through this driver, not with "open for writing", and SWMR readers want both (as the
      default driver writes them). The superblock is patched on its way out to carry both
      (with its lookup3 checksum recomputed), so a reader can open the file live or after a crash.

    Created with mode ``"xb+"``: an existing file is never overwritten (FileExistsError).
    """

    def __init__(self, path: str | Path) -> None:
        super().__init__(str(path), "xb+")
        self.error: OSError | None = None
        self.dropped_bytes = 0

    def write(self, data: Any) -> int:  # type: ignore[override]
        """Write all of ``data`` at the current position; after a failure, pretend to."""
        view = memoryview(data).cast("B")
        size = view.nbytes
        if self.error is not None:
            self.dropped_bytes += size
            return size
        if self.tell() == 0 and size >= 48 and bytes(view[:8]) == HDF5_SIGNATURE:
            view = memoryview(_mark_open_for_writing(bytes(view)))
        done = 0
        try:
            while done < size:
                n = super().write(view[done:])
                if not n:
                    raise OSError(f"write of {size - done} bytes wrote nothing")
                done += n
        except OSError as exc:
            self.error = exc
            self.dropped_bytes += size - done
        return size

    def truncate(self, size: int | None = None) -> int:  # type: ignore[override]
        """Set the file's length; after a failure, pretend to."""
        if self.error is None:
            try:
                return super().truncate(size)
            except OSError as exc:
                self.error = exc
        return self.tell() if size is None else size

    def sync(self) -> None:
        """fsync the file (an error is kept like a write error)."""
        if self.error is None:
            try:
                os.fsync(self.fileno())
            except OSError as exc:
                self.error = exc


def _mark_open_for_writing(block: bytes) -> bytes:
    """A superblock (version 2 or 3) with "open for writing" added to "SWMR writing"."""
    version, size_offsets, flags = block[8], block[9], block[11]
    end = 12 + 4 * size_offsets
    if version not in (2, 3) or len(block) < end + 4 or not flags & _SWMR_WRITE_ACCESS or flags & _WRITE_ACCESS:
        return block
    head = bytearray(block[: end + 4])
    if _lookup3(bytes(head[:end])) != int.from_bytes(head[end : end + 4], "little"):
        return block  # not a superblock we understand: leave it alone
    head[11] = flags | _WRITE_ACCESS
    head[end : end + 4] = _lookup3(bytes(head[:end])).to_bytes(4, "little")
    return bytes(head) + block[end + 4 :]


def _lookup3(data: bytes, initval: int = 0) -> int:
    """Bob Jenkins' lookup3 ``hashlittle``, the checksum of HDF5's superblock."""
    mask = 0xFFFFFFFF

    def rot(x: int, k: int) -> int:
        return ((x << k) | (x >> (32 - k))) & mask

    length = len(data)
    a = b = c = (0xDEADBEEF + length + initval) & mask
    i = 0
    while length > 12:
        a = (a + int.from_bytes(data[i : i + 4], "little")) & mask
        b = (b + int.from_bytes(data[i + 4 : i + 8], "little")) & mask
        c = (c + int.from_bytes(data[i + 8 : i + 12], "little")) & mask
        a = (a - c) & mask
        a ^= rot(c, 4)
        c = (c + b) & mask
        b = (b - a) & mask
        b ^= rot(a, 6)
        a = (a + c) & mask
        c = (c - b) & mask
        c ^= rot(b, 8)
        b = (b + a) & mask
        a = (a - c) & mask
        a ^= rot(c, 16)
        c = (c + b) & mask
        b = (b - a) & mask
        b ^= rot(a, 19)
        a = (a + c) & mask
        c = (c - b) & mask
        c ^= rot(b, 4)
        b = (b + a) & mask
        length -= 12
        i += 12
    if length == 0:
        return c
    tail = data[i:] + bytes(12 - length)
    a = (a + int.from_bytes(tail[0:4], "little")) & mask
    b = (b + int.from_bytes(tail[4:8], "little")) & mask
    c = (c + int.from_bytes(tail[8:12], "little")) & mask
    c ^= b
    c = (c - rot(b, 14)) & mask
    a ^= c
    a = (a - rot(c, 11)) & mask
    b ^= a
    b = (b - rot(a, 25)) & mask
    c ^= b
    c = (c - rot(b, 16)) & mask
    a ^= c
    a = (a - rot(c, 4)) & mask
    b ^= a
    b = (b - rot(a, 14)) & mask
    c ^= b
    c = (c - rot(b, 24)) & mask
    return c


class RunFile:
    """One recording file being written (layout: :mod:`angvel.instrument.acquire.h5layout`, docs/recording.md).

    path: the new file (must not exist); meta: the run; part: part number (0 for the first
    file of a run); first_index: run index of ``raw[0]``; encoding: "float32" (for samples
    that are float32 values, e.g. the protocol's F32 format — lossless) or "float64";
    slots, n_features, n_reparam: shape of the results rows; fsync: fsync after each flush.
    Raises RecorderError if the file cannot be created.
    """

    def __init__(
        self,
        path: str | Path,
        meta: RunMetadata,
        *,
        part: int = 0,
        first_index: int = 0,
        encoding: str = "float32",
        slots: int = 8,
        n_features: int = 29,
        n_reparam: int = 0,
        fsync: bool = True,
    ) -> None:
        if encoding not in ENCODINGS:
            raise ParameterError(f"sample encoding must be one of {ENCODINGS}, got {encoding!r}")
        self.path = Path(path)
        self.meta = meta
        self.part = part
        self.first_index = int(first_index)
        self.encoding = encoding
        self.fsync = fsync
        self.n_raw = 0
        self.n_bursts = 0
        self.n_lost = 0
        self.flushes = 0
        self.opened_monotonic = time.monotonic()
        self._results_dtype = results_dtype(slots, n_features, n_reparam)
        self._stage = np.empty(RAW_CHUNK, dtype=np.dtype(encoding))
        self.error: BaseException | None = None
        self.h5: h5py.File | None = None
        self.closed = False
        try:
            self.guard = GuardedFile(self.path)
        except FileExistsError:
            raise RecorderError(f"cannot create recording {str(self.path)!r}: the file exists (never overwritten)") from None
        except OSError as exc:
            raise RecorderError(f"cannot create recording {str(self.path)!r}: {exc}") from exc
        try:
            self.h5 = h5py.File(self.guard, "w", libver="latest", rdcc_nbytes=8 << 20)
        except (OSError, RuntimeError, ValueError) as exc:
            self.guard.close()
            raise RecorderError(f"cannot create recording {str(self.path)!r}: {exc}") from exc
        self._io("creating the file", self._create)

    def _create(self) -> None:
        assert self.h5 is not None
        self._layout()
        self.h5.swmr_mode = True
        self.h5.flush()

    def _layout(self) -> None:
        m = self.meta
        f = self.h5
        f.attrs["format"] = FORMAT_NAME
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["angvel_version"] = __version__
        f.attrs["created_utc"] = datetime.now(timezone.utc).isoformat()
        g = f.create_group(m.group_name)
        self.group = g
        attrs = {
            "run_id": m.run_id,
            "part": self.part,
            "first_index": self.first_index,
            "fs_hz": m.fs_hz,
            "start_time_utc": m.start_utc,
            "start_time_unix": m.start_unix,
            "scene": m.scene_name,
            "scene_hash": m.scene_hash,
            "preset": str(m.preset.get("name", "")),
            "model": m.model,
            "model_name": str((m.model_identity or {}).get("name", "")),
            "model_sha256": str((m.model_identity or {}).get("sha256", "")),
            "schema": str(m.schema.get("id", "")),
            "daq_driver": str(m.daq.get("driver", "")),
            "daq_identity": str(m.daq.get("identity", "")),
            "rig": str(m.rig.get("name", "")),
        }
        for key, value in m.versions.items():
            attrs[f"version_{key}"] = str(value)
        for key, value in attrs.items():
            g.attrs[key] = value
        raw = g.create_dataset(
            "raw", shape=(0,), maxshape=(None,), dtype=self.encoding, chunks=(RAW_CHUNK,), fillvalue=np.nan
        )
        raw.attrs["units"] = "V"
        raw.attrs["scale"] = 1.0  # V per stored unit
        raw.attrs["offset"] = 0.0  # V
        raw.attrs["fs_hz"] = m.fs_hz
        raw.attrs["first_index"] = self.first_index
        raw.attrs["lost_samples"] = "NaN; listed in lost"
        g.create_dataset("bursts", shape=(0,), maxshape=(None,), dtype=bursts_dtype(), chunks=(TABLE_CHUNK,))
        g.create_dataset("results", shape=(0,), maxshape=(None,), dtype=self._results_dtype, chunks=(TABLE_CHUNK,))
        g.create_dataset("lost", shape=(0,), maxshape=(None,), dtype=lost_dtype(), chunks=(TABLE_CHUNK,))
        g.create_dataset("progress", shape=(1,), dtype=progress_dtype())
        config = {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "run": {"run_id": m.run_id, "start_unix": m.start_unix, "start_utc": m.start_utc, "fs_hz": m.fs_hz},
            "part": self.part,
            "first_index": self.first_index,
            "scene": {"name": m.scene_name, "hash": m.scene_hash, "parameters": m.scene},
            "preset": m.preset,
            "model": m.model,
            "model_identity": m.model_identity,
            "detector": m.detector,
            "schema": m.schema,
            "daq": m.daq,
            "rig": m.rig,
            "processing": m.processing,
            "versions": m.versions,
            "encoding": self.encoding,
        }
        g.create_dataset("config", data=json.dumps(config, indent=1, default=str))
        self._write_progress("recording", "", complete=False)

    # -- appending ------------------------------------------------------------------------------

    def append_raw(self, samples: np.ndarray) -> None:
        """Append float64 samples (V) at the end of ``raw``. Raises RecorderError if they are
        not exactly representable in the file's encoding, or on a write error."""
        n = int(samples.size)
        if n == 0:
            return
        if self.encoding == "float32":
            for a in range(0, n, RAW_CHUNK):
                piece = samples[a : a + RAW_CHUNK]
                stage = self._stage[: piece.size]
                np.copyto(stage, piece, casting="same_kind")
                if not np.array_equal(stage, piece, equal_nan=True):
                    raise RecorderError(
                        f"{self.path}: samples are not float32 values (the DAQ does not send F32); "
                        "record with encoding float64"
                    )

        def write() -> None:
            ds = self.group["raw"]
            ds.resize((self.n_raw + n,))
            for a in range(0, n, RAW_CHUNK):
                piece = samples[a : a + RAW_CHUNK]
                stage = self._stage[: piece.size]
                np.copyto(stage, piece, casting="same_kind")
                ds[self.n_raw + a : self.n_raw + a + piece.size] = stage

        self._io("writing raw samples", write)
        self.n_raw += n

    def append_filler(self, n: int) -> None:
        """Append ``n`` NaN samples (for samples that were lost; list them with :meth:`append_lost`)."""
        if n <= 0:
            return

        def write() -> None:
            ds = self.group["raw"]
            ds.resize((self.n_raw + n,))
            self._stage[:] = np.nan
            for a in range(0, n, RAW_CHUNK):
                m = min(RAW_CHUNK, n - a)
                ds[self.n_raw + a : self.n_raw + a + m] = self._stage[:m]

        self._io("writing lost-sample filler", write)
        self.n_raw += n

    def append_results(self, results: list[LiveResult], fs: float) -> None:
        """Append one ``bursts`` row and one ``results`` row per result."""
        if not results:
            return
        b_rows = np.zeros(len(results), dtype=bursts_dtype())
        r_rows = np.zeros(len(results), dtype=self._results_dtype)
        for i, res in enumerate(results):
            _fill_burst_row(b_rows[i], res.burst, res.sequence)
            _fill_result_row(r_rows[i], res)

        def write() -> None:
            for name, rows in (("bursts", b_rows), ("results", r_rows)):
                ds = self.group[name]
                ds.resize((self.n_bursts + len(rows),))
                ds[self.n_bursts :] = rows

        self._io("writing results", write)
        self.n_bursts += len(results)

    def append_lost(self, start: int, stop: int, kind: str, reason: str) -> None:
        """Append one ``lost`` row: run samples [start, stop) that ``kind`` did not get."""
        row = np.zeros(1, dtype=lost_dtype())
        row[0] = (start, stop, fixed_text(kind, KIND_BYTES), fixed_text(reason, REASON_BYTES))

        def write() -> None:
            ds = self.group["lost"]
            ds.resize((self.n_lost + 1,))
            ds[self.n_lost :] = row

        self._io("writing lost ranges", write)
        self.n_lost += 1

    # -- flushing and closing -------------------------------------------------------------------

    def flush(self, state: str = "recording", error: str = "", complete: bool = False) -> None:
        """Make everything appended so far durable: flush the data, then rewrite ``progress``
        and flush again (so ``progress`` never claims more than is on disk), fsync if asked.
        Raises RecorderError on a write error (the file is then abandoned, see the module
        docstring)."""

        def write() -> None:
            assert self.h5 is not None
            self.h5.flush()
            self._write_progress(state, error, complete)
            self.h5.flush()
            if self.fsync:
                self.guard.sync()

        self._io("flushing", write)
        self.flushes += 1

    def close(self, state: str, error: str = "", complete: bool = False) -> None:
        """Final flush (``progress`` says ``state`` and whether the run is ``complete``) and
        close. Raises RecorderError if the final flush fails (the file is closed anyway).
        Idempotent."""
        if self.closed:
            return
        try:
            if self.error is None:
                self.flush(state, error, complete)
        finally:
            self._close()

    def _close(self) -> None:
        if self.closed:
            return
        self.closed = True
        h5, self.h5 = self.h5, None
        if h5 is not None:
            try:
                h5.close()
            except Exception as exc:  # the guard drops writes after an error: should not happen
                log.error("closing %s failed: %s", self.path, exc)
        try:
            self.guard.close()
        except OSError as exc:
            log.error("closing %s failed: %s", self.path, exc)

    def _io(self, what: str, action: Callable[[], None]) -> None:
        """Run an HDF5 write; if it failed (an exception, or a write the guard saw fail),
        close the file — its later writes are dropped — and raise RecorderError."""
        if self.error is not None or self.h5 is None:
            raise RecorderError(f"{what} in {str(self.path)!r}: the file was abandoned after {self.error}")
        try:
            action()
        except (OSError, RuntimeError, ValueError, KeyError) as exc:
            if self.guard.error is None:
                self.guard.error = exc if isinstance(exc, OSError) else OSError(str(exc))
        if self.guard.error is not None:
            self.error = self.guard.error
            self._close()
            raise RecorderError(f"{what} in {str(self.path)!r} failed: {_short(self.error)}") from self.error

    @property
    def failed(self) -> BaseException | None:
        """The write error that stopped this file, if any."""
        return self.error

    def size_bytes(self) -> int:
        """Bytes on disk (0 if the file is gone)."""
        try:
            return self.path.stat().st_size
        except OSError:
            return 0

    def _write_progress(self, state: str, error: str, complete: bool) -> None:
        row = np.zeros(1, dtype=progress_dtype())
        row[0] = (
            self.n_raw,
            self.n_bursts,
            self.n_lost,
            self.flushes + 1,
            int(complete),
            time.time(),
            fixed_text(state, KIND_BYTES),
            fixed_text(error, REASON_BYTES),
        )
        self.group["progress"][0:1] = row


def _short(exc: BaseException) -> str:
    """An HDF5 error message without its multi-line detail (e.g. 'File too large')."""
    text = " ".join(str(exc).split())
    m = re.search(r"error message = '([^']*)'", text)
    return f"{m.group(1)} ({text[:160]})" if m else text[:300]


def _fill_burst_row(row: np.void, b: Burst, sequence: int) -> None:
    row["sequence"] = sequence
    row["start"] = b.start
    row["stop"] = b.stop
    row["core_start"] = b.core_start
    row["core_stop"] = b.core_stop
    row["context_start"] = b.context_start
    row["context_stop"] = b.context_start + b.context.size
    row["detector_reason"] = fixed_text(b.reason, DETECTOR_REASON_BYTES)
    row["noise_level"] = b.noise_level
    row["noise_sigma"] = b.noise_sigma


def _fill_result_row(row: np.void, res: LiveResult) -> None:
    a = res.analysis
    f = a.fit
    row["sequence"] = res.sequence
    row["start"] = res.burst.start
    row["status"] = STATUS_CODES[res.status.value]
    row["reason"] = fixed_text(res.reason, REASON_BYTES)
    nan = math.nan
    row["has_fit"] = int(f is not None)
    row["n_gaussians"] = f.n_gaussians if f is not None else 0
    row["r2"] = f.r2 if f is not None else nan
    k = row["amplitude_V"].shape[0]
    for col in ("amplitude_V", "centre_s", "width_s"):
        row[col] = nan
    if f is not None:
        row["offset_V"] = f.offset
        n = min(f.n_gaussians, k)
        amp = np.full(k, nan)
        cen = np.full(k, nan)
        wid = np.full(k, nan)
        amp[:n] = np.asarray(f.amplitude)[:n]
        cen[:n] = np.asarray(f.centre)[:n]
        wid[:n] = np.asarray(f.width)[:n]
        row["amplitude_V"], row["centre_s"], row["width_s"] = amp, cen, wid
        row["peak_snr"] = f.peak_snr
        row["converged_to_noise"] = int(bool(f.converged_to_noise))
        row["nfev"] = int(f.nfev)
    else:
        row["offset_V"] = nan
        row["peak_snr"] = nan
    nf = row["features"].shape[0]
    if a.features is not None:
        row["has_features"] = 1
        row["features"] = a.features
    else:
        row["features"] = np.full(nf, nan)
    room = row["features_reparam"].shape[0]
    extra = a.reparam_features[:room]
    row["n_reparam"] = len(extra)
    rep = np.full((room, nf), nan)
    for i, v in enumerate(extra):
        rep[i] = v
    row["features_reparam"] = rep
    row["has_omega"] = int(res.has_omega)
    row["omega"] = res.omega if res.omega is not None else nan
    row["omega_std"] = res.omega_std if res.omega_std is not None else nan
    row["R"] = res.R if res.R is not None else nan
    row["flags"] = res.flags
    row["has_latency"] = int(res.latency_s is not None)
    row["latency_s"] = res.latency_s if res.latency_s is not None else nan
