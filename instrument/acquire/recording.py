"""The HDF5 recording format (docs/recording.md): writing one file, reading it back, and
re-analyzing it offline with the code the live path runs.

One file holds one run (or one part of a run when the daemon rotates files) in one group,
``/run_<start UTC>_<id>``, with the raw signal (chunked, appendable, units and scale as
attributes), one row per burst in ``bursts`` and ``results`` (aligned), the lost-sample
ranges in ``lost``, the whole configuration as a JSON dataset ``config``, and a one-row
``progress`` table rewritten after every flush. The file is opened for single-writer /
multiple-reader access (SWMR, libver latest) so it can be watched live, and after a crash,
``kill -9`` or a full disk it opens and holds everything up to the last flush
(``progress`` says how much that is).

A write error (disk full, I/O error) leaves the HDF5 library with dirty caches it can never
write, so it cannot close the file, and it crashes the process when it tries again at exit.
:class:`RunFile` therefore *abandons* a file after a write error: it points the file's
descriptor at ``/dev/null`` (``dup2``), so the library's last writes go nowhere and the close
succeeds. The file on disk is then exactly as the last successful write left it — the state
a crash leaves, which SWMR keeps readable.
"""

from __future__ import annotations

import json
import logging
import math
import os
import platform
import re
import subprocess
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from instrument import __version__
from instrument.acquire.errors import RecorderError, RecordingFormatError
from instrument.acquire.results import FitTask, LiveResult, OmegaPredictor, attach_estimates, fit_task
from instrument.errors import ParameterError
from instrument.signal.analysis import BurstResult
from instrument.signal.detector import Burst, BurstDetector, DetectorSettings
from instrument.signal.features import FeatureSchema
from instrument.signal.presets import FitPreset, get_preset

log = logging.getLogger(__name__)

FORMAT_NAME = "angvel.recording"
FORMAT_VERSION = 1
#: Samples per HDF5 chunk of the raw signal.
RAW_CHUNK = 65536
#: Rows per HDF5 chunk of the tables.
TABLE_CHUNK = 256
#: Bytes of the fixed-length UTF-8 text columns.
REASON_BYTES = 128
DETECTOR_REASON_BYTES = 64
KIND_BYTES = 16
#: Status codes of ``results.status``.
STATUS_CODES = {"accepted": 0, "rejected": 1, "skipped": 2}
STATUS_NAMES = {v: k for k, v in STATUS_CODES.items()}
#: Sample encodings of ``raw`` (numpy dtype names).
ENCODINGS = ("float32", "float64")


def _text(nbytes: int) -> Any:
    return h5py.string_dtype("utf-8", nbytes)


def fixed_text(text: str, nbytes: int) -> bytes:
    """``text`` as UTF-8 of at most ``nbytes`` bytes, cut at a character boundary."""
    raw = text.encode("utf-8")
    if len(raw) <= nbytes:
        return raw
    return raw[:nbytes].decode("utf-8", errors="ignore").encode("utf-8")


def bursts_dtype() -> np.dtype:
    """Row type of ``bursts``: one detected burst (run sample indices, the detector's verdict,
    noise floor and σ in V, the span its samples may use for other tails)."""
    return np.dtype(
        [
            ("sequence", "<i8"),
            ("start", "<i8"),
            ("stop", "<i8"),
            ("core_start", "<i8"),
            ("core_stop", "<i8"),
            ("context_start", "<i8"),
            ("context_stop", "<i8"),
            ("detector_reason", _text(DETECTOR_REASON_BYTES)),
            ("noise_level", "<f8"),
            ("noise_sigma", "<f8"),
        ]
    )


def results_dtype(slots: int, n_features: int, n_reparam: int) -> np.dtype:
    """Row type of ``results`` for ``slots`` Gaussian slots, ``n_features`` features and room
    for ``n_reparam`` extra parameterizations (see docs/recording.md for every column)."""
    k, f, p = slots, n_features, max(1, n_reparam)
    return np.dtype(
        [
            ("sequence", "<i8"),
            ("start", "<i8"),
            ("status", "u1"),
            ("reason", _text(REASON_BYTES)),
            ("has_fit", "u1"),
            ("n_gaussians", "<i2"),
            ("r2", "<f8"),
            ("offset_V", "<f8"),
            ("amplitude_V", "<f8", (k,)),
            ("centre_s", "<f8", (k,)),
            ("width_s", "<f8", (k,)),
            ("peak_snr", "<f8"),
            ("converged_to_noise", "u1"),
            ("nfev", "<i8"),
            ("has_features", "u1"),
            ("features", "<f8", (f,)),
            ("n_reparam", "<i2"),
            ("features_reparam", "<f8", (p, f)),
            ("has_omega", "u1"),
            ("omega", "<f8"),
            ("omega_std", "<f8"),
            ("R", "<f8"),
            ("flags", "<i8"),
            ("has_latency", "u1"),
            ("latency_s", "<f8"),
        ]
    )


def lost_dtype() -> np.dtype:
    """Row type of ``lost``: run samples [start, stop) that ``kind`` did not get ("daq": never
    reached the host, stored as NaN; "recorder": the recorder fell behind, stored as NaN;
    "processing": the detector fell behind, the raw samples are fine) and why."""
    return np.dtype([("start", "<i8"), ("stop", "<i8"), ("kind", _text(KIND_BYTES)), ("reason", _text(REASON_BYTES))])


def progress_dtype() -> np.dtype:
    """Row type of the one-row ``progress`` table, rewritten after each flush."""
    return np.dtype(
        [
            ("raw_samples", "<i8"),
            ("bursts", "<i8"),
            ("lost", "<i8"),
            ("flushes", "<i8"),
            ("complete", "u1"),
            ("updated_unix", "<f8"),
            ("state", _text(KIND_BYTES)),
            ("error", _text(REASON_BYTES)),
        ]
    )


def software_versions() -> dict[str, str]:
    """Versions of angvel and of the libraries that shape a recording's numbers."""
    import scipy

    return {
        "angvel": __version__,
        "git": _git_revision(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "h5py": h5py.__version__,
        "hdf5": h5py.version.hdf5_version,
    }


def _git_revision() -> str:
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.strip() if out.returncode == 0 else ""


def detector_settings_to_dict(settings: DetectorSettings) -> dict:
    """The detector settings as a JSON-ready dict (inverse: :func:`detector_settings_from_dict`)."""
    return asdict(settings)


def detector_settings_from_dict(d: dict) -> DetectorSettings:
    """Detector settings from :func:`detector_settings_to_dict`'s dict (lists back to tuples)."""
    d = dict(d)
    d["split_table"] = tuple(tuple(float(v) for v in row) for row in d["split_table"])
    d["tail_fraction"] = tuple(float(v) for v in d["tail_fraction"])
    return DetectorSettings(**d)


@dataclass(frozen=True)
class RunMetadata:
    """What a recording says about its run.

    run_id: unique id (hex); start_unix: start time (s since the epoch); fs_hz: sample rate;
    scene_name, scene_hash, scene: the scene (its parameters as a dict); preset: the fitter
    preset (as a dict); model: regressor name ("none"); detector: detector settings (dict);
    schema: feature schema (dict); daq: driver name, identity, rate, range, channel; rig: the
    rig configuration (dict); processing: worker settings; versions: software versions.
    """

    run_id: str
    start_unix: float
    fs_hz: float
    scene_name: str
    scene_hash: str
    scene: dict
    preset: dict
    model: str
    detector: dict
    schema: dict
    daq: dict = field(default_factory=dict)
    rig: dict = field(default_factory=dict)
    processing: dict = field(default_factory=dict)
    versions: dict = field(default_factory=dict)

    @property
    def start_utc(self) -> str:
        """Start time, ISO 8601 UTC."""
        return datetime.fromtimestamp(self.start_unix, timezone.utc).isoformat()

    @property
    def group_name(self) -> str:
        """The run group's name: ``run_<YYYYmmddTHHMMSSZ>_<first 8 hex of the id>``."""
        stamp = datetime.fromtimestamp(self.start_unix, timezone.utc).strftime("%Y%m%dT%H%M%SZ")
        return f"run_{stamp}_{self.run_id[:8]}"

    @staticmethod
    def new_id() -> str:
        """A fresh run id."""
        return uuid.uuid4().hex


class RunFile:
    """One recording file being written (see the module docstring for the layout).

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
        if self.path.exists():
            raise RecorderError(f"cannot create recording {str(self.path)!r}: the file exists (never overwritten)")
        try:
            self.h5 = h5py.File(self.path, "x", libver="latest", rdcc_nbytes=8 << 20)
        except (OSError, RuntimeError, ValueError) as exc:
            raise RecorderError(f"cannot create recording {str(self.path)!r}: {exc}") from exc
        self._fd = int(self.h5.id.get_vfd_handle())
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
                os.fsync(self._fd)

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
        if h5 is None:
            return
        try:
            h5.close()
        except Exception as exc:  # after abandoning, writes go to /dev/null: should not happen
            log.error("closing %s failed: %s", self.path, exc)

    def _io(self, what: str, action: Callable[[], None]) -> None:
        """Run an HDF5 write; on failure abandon the file and raise RecorderError."""
        if self.error is not None or self.h5 is None:
            raise RecorderError(f"{what} in {str(self.path)!r}: the file was abandoned after {self.error}")
        try:
            action()
        except (OSError, RuntimeError, ValueError, KeyError) as exc:
            self._abandon(exc)
            raise RecorderError(f"{what} in {str(self.path)!r} failed: {_short(exc)}") from exc

    def _abandon(self, exc: BaseException) -> None:
        """After a write error: point the descriptor at /dev/null so the library's remaining
        writes succeed nowhere, then close; the file keeps what was written before."""
        self.error = exc
        try:
            null = os.open(os.devnull, os.O_RDWR)
            try:
                os.dup2(null, self._fd)
            finally:
                os.close(null)
        except OSError as exc2:
            log.error("%s: cannot detach the file after a write error: %s", self.path, exc2)
        self._close()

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


# --- reading --------------------------------------------------------------------------------


class RecordedSignal:
    """The raw signal of a recording, read on demand (float64 V; lost samples are NaN).

    Indices are file-local (``0`` is run index :attr:`first_index`). ``len()`` is the number of
    samples that were flushed (the progress table), never more.
    """

    def __init__(self, dataset: h5py.Dataset, n_valid: int, first_index: int, fs: float) -> None:
        self.dataset = dataset
        self.n_valid = int(n_valid)
        self.first_index = int(first_index)
        self.fs = float(fs)
        self.units = str(dataset.attrs.get("units", "V"))
        self.scale = float(dataset.attrs.get("scale", 1.0))
        self.offset = float(dataset.attrs.get("offset", 0.0))

    def __len__(self) -> int:
        return self.n_valid

    @property
    def shape(self) -> tuple[int]:
        """(number of samples,)."""
        return (self.n_valid,)

    def read(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Samples [start, stop) (file-local indices) as float64 V."""
        stop = self.n_valid if stop is None else min(int(stop), self.n_valid)
        start = max(0, int(start))
        if stop <= start:
            return np.empty(0, dtype=np.float64)
        x = self.dataset[start:stop].astype(np.float64)
        if self.scale != 1.0 or self.offset != 0.0:
            x = x * self.scale + self.offset
        return x

    def __getitem__(self, key: slice) -> np.ndarray:
        if not isinstance(key, slice) or key.step not in (None, 1):
            raise ParameterError("a recorded signal is read by contiguous slices, e.g. signal[a:b]")
        start, stop, _ = key.indices(self.n_valid)
        return self.read(start, stop)

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        x = self.read()
        return x if dtype is None else x.astype(dtype)


@dataclass
class Recording:
    """An open recording (a context manager; :meth:`close` releases the file).

    Unpacks as ``signal, fs, metadata, results = open_recording(path)``. signal: the raw
    samples (:class:`RecordedSignal`); fs: Hz; metadata: the run group's attributes plus the
    ``config`` JSON (under ``"config"``); results: one dict per burst, in the form of
    :meth:`LiveResult.to_json`; bursts: the ``bursts`` table; lost: lost ranges (dicts);
    complete: the writer closed it after the whole run; progress: the progress row as a dict
    (``raw_samples`` and ``bursts`` say how much was flushed; only that much is read).
    """

    path: Path
    run: str
    signal: RecordedSignal
    fs: float
    metadata: dict
    results: list[dict]
    bursts: np.ndarray
    lost: list[dict]
    complete: bool
    progress: dict
    _file: h5py.File | None = None

    def __iter__(self) -> Iterator[Any]:
        return iter((self.signal, self.fs, self.metadata, self.results))

    @property
    def first_index(self) -> int:
        """Run index of the first sample in this file."""
        return self.signal.first_index

    @property
    def config(self) -> dict:
        """The run's configuration (the ``config`` JSON dataset)."""
        return self.metadata["config"]

    def close(self) -> None:
        """Close the file. Idempotent."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _open_h5(path: Path) -> h5py.File:
    try:
        return h5py.File(path, "r", libver="latest", swmr=True)
    except FileNotFoundError:
        raise RecordingFormatError(f"recording {str(path)!r} does not exist") from None
    except OSError as exc:
        first = exc
    try:  # not written in SWMR mode (another program's file, or a very old one)
        return h5py.File(path, "r")
    except OSError as exc:
        raise RecordingFormatError(f"{str(path)!r} cannot be opened as an HDF5 recording: {first}") from exc


def open_recording(path: str | Path, run: str | None = None) -> Recording:
    """Open an angvel recording for reading — also one still being written (SWMR), or one whose
    writer crashed or hit a write error (it holds what was flushed; ``progress`` says how much).

    run: the run group (default: the only one). Returns a :class:`Recording` (unpack it as
    ``signal, fs, metadata, results``). Raises RecordingFormatError if the file is missing,
    not HDF5, not an angvel recording, or of a newer format version.
    """
    p = Path(path)
    h5 = _open_h5(p)
    try:
        if h5.attrs.get("format") != FORMAT_NAME:
            raise RecordingFormatError(f"{str(p)!r} is an HDF5 file but not an angvel recording")
        version = int(h5.attrs.get("format_version", 0))
        if version > FORMAT_VERSION:
            raise RecordingFormatError(f"{str(p)!r} has format version {version}; this angvel reads up to {FORMAT_VERSION}")
        runs = [k for k in h5.keys() if k.startswith("run_")]
        if run is None:
            if len(runs) != 1:
                raise RecordingFormatError(f"{str(p)!r} holds runs {runs}; name one")
            run = runs[0]
        elif run not in runs:
            raise RecordingFormatError(f"{str(p)!r} has no run {run!r} (runs: {runs})")
        g = h5[run]
        rec = _read_group(p, run, g)
        rec._file = h5
        return rec
    except BaseException:
        h5.close()
        raise


def _decode(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.generic):
        return value.item()
    return value


def _read_group(path: Path, run: str, g: h5py.Group) -> Recording:
    for name in ("raw", "bursts", "results", "lost", "progress", "config"):
        if name not in g:
            raise RecordingFormatError(f"{str(path)!r}: run {run!r} has no {name!r} dataset")
    prog_row = g["progress"][0]
    progress = {name: _decode(prog_row[name]) for name in prog_row.dtype.names}
    raw = g["raw"]
    n_raw = min(int(progress["raw_samples"]), raw.shape[0])
    n_rows = min(int(progress["bursts"]), g["results"].shape[0], g["bursts"].shape[0])
    n_lost = min(int(progress["lost"]), g["lost"].shape[0])
    config = json.loads(_decode(g["config"][()]))
    meta = {k: _decode(v) for k, v in g.attrs.items()}
    meta["config"] = config
    fs = float(meta["fs_hz"])
    first = int(meta.get("first_index", 0))
    rows = g["results"][:n_rows]
    bursts = g["bursts"][:n_rows]
    results = [_record(rows[i], bursts[i], fs) for i in range(n_rows)]
    lost_rows = g["lost"][:n_lost]
    lost = [
        {"start": int(r["start"]), "stop": int(r["stop"]), "kind": _decode(r["kind"]), "reason": _decode(r["reason"])}
        for r in lost_rows
    ]
    return Recording(
        path=path,
        run=run,
        signal=RecordedSignal(raw, n_raw, first, fs),
        fs=fs,
        metadata=meta,
        results=results,
        bursts=bursts,
        lost=lost,
        complete=bool(progress["complete"]),
        progress=progress,
    )


def _opt(flag: Any, value: Any) -> float | None:
    return float(value) if int(flag) else None


def _record(r: np.void, b: np.void, fs: float) -> dict:
    """One results row as the dict :meth:`LiveResult.to_json` gives."""
    start = int(b["start"])
    status = STATUS_NAMES[int(r["status"])]
    has_fit = bool(r["has_fit"])
    n = int(r["n_gaussians"])
    rec: dict = {
        "start": start,
        "stop": int(b["stop"]),
        "core_start": int(b["core_start"]),
        "core_stop": int(b["core_stop"]),
        "t_start_s": start / fs,
        "accepted": status == "accepted",
        "reason": _decode(r["reason"]),
        "noise_level": float(b["noise_level"]),
        "noise_sigma": float(b["noise_sigma"]),
        "n_gaussians": n if has_fit else 0,
        "r2": float(r["r2"]) if has_fit else None,
    }
    if has_fit and n:
        rec["fit"] = {
            "offset_V": float(r["offset_V"]),
            "amplitude_V": r["amplitude_V"][:n].tolist(),
            "centre_s": r["centre_s"][:n].tolist(),
            "width_s": r["width_s"][:n].tolist(),
            "peak_snr": float(r["peak_snr"]),
            "converged_to_noise": bool(r["converged_to_noise"]),
            "nfev": int(r["nfev"]),
        }
    rec["features"] = r["features"].tolist() if r["has_features"] else None
    n_rep = int(r["n_reparam"])
    if n_rep:
        rec["features_reparam"] = [r["features_reparam"][i].tolist() for i in range(n_rep)]
    rec["sequence"] = int(r["sequence"])
    rec["status"] = status
    rec["omega"] = _opt(r["has_omega"], r["omega"])
    rec["omega_std"] = _opt(r["has_omega"], r["omega_std"])
    rec["R"] = _opt(r["has_omega"], r["R"])
    rec["flags"] = int(r["flags"])
    rec["latency_s"] = _opt(r["has_latency"], r["latency_s"])
    return rec


# --- offline re-analysis --------------------------------------------------------------------


def analyze_recording(
    source: str | Path | Recording,
    preset: str | FitPreset | None = None,
    scene: Any = None,
    *,
    seed: int | None = None,
    predictor: OmegaPredictor | None = None,
    chunk: int = 1 << 18,
    progress: Callable[[int], None] | None = None,
    predict_batch: int = 256,
) -> Iterator[LiveResult]:
    """Re-analyze a recording with the live path's code: the same streaming detector and the
    same fit call, on the recorded samples. Yields :class:`LiveResult` in burst order, with run
    sample indices; ``r.to_json(fs)`` gives the records ``angvel analyze`` writes.

    preset: a preset name or object (default: the one the run used, as recorded); scene: a
    scene name, path or :class:`Scene` to re-tune the detector for (default: the recorded
    detector settings, exactly as live); seed: tail seed (default: the recorded one);
    predictor: optional Ω regressor (batched like live); progress: called with the number of
    samples consumed per chunk.

    With the defaults, the results of a complete, single-file recording equal the live ones
    (except ``latency_s``, which is None offline, and bursts that were ``skipped`` live, which
    are fitted here). A later part of a rotated run is analyzed as a signal of its own (the
    detector starts afresh at its first sample), so bursts near its start may differ.
    Raises RecordingFormatError for an unreadable file, ParameterError for a bad preset/scene.
    """
    rec = source if isinstance(source, Recording) else open_recording(source)
    own = not isinstance(source, Recording)
    try:
        cfg = rec.config
        fs = rec.fs
        if preset is None:
            fit_preset = FitPreset(**cfg["preset"])
        elif isinstance(preset, FitPreset):
            fit_preset = preset
        else:
            fit_preset = get_preset(str(preset))
        if scene is None:
            settings = detector_settings_from_dict(cfg["detector"])
            slots = int(cfg["schema"]["slots"])
        else:
            from instrument.sim.scene import Scene, load_scene

            sc = scene if isinstance(scene, Scene) else load_scene(scene)
            tail = int(cfg["detector"].get("tail_seed", 0))
            settings = DetectorSettings.for_scene(sc, fs=fs, tail_seed=tail)
            slots = 2 * abs(int(getattr(sc.beam, "l", 4)))
        if seed is not None:
            settings = replace(settings, tail_seed=int(seed))
        if not math.isclose(settings.fs, fs, rel_tol=1e-12):
            settings = replace(settings, fs=fs)
        yield from _analyze(rec, settings, fit_preset, slots, predictor, chunk, progress, predict_batch)
    finally:
        if own:
            rec.close()


def _analyze(
    rec: Recording,
    settings: DetectorSettings,
    preset: FitPreset,
    slots: int,
    predictor: OmegaPredictor | None,
    chunk: int,
    progress: Callable[[int], None] | None,
    predict_batch: int,
) -> Iterator[LiveResult]:
    det = BurstDetector(settings)
    offset = rec.first_index
    sequence = 0
    pending: list[LiveResult] = []

    def analyze(bursts: list[Burst]) -> Iterator[LiveResult]:
        nonlocal sequence, pending
        for b in bursts:
            if offset:
                b = _shift(b, offset)
            if b.ok:
                res = fit_task(FitTask(b, settings.fs, slots, preset, settings.tail_seed))
            else:
                res = BurstResult(b, None, None)
            pending.append(LiveResult(sequence, res))
            sequence += 1
            if len(pending) >= predict_batch:
                yield from attach_estimates(pending, predictor)
                pending = []

    n = len(rec.signal)
    for a in range(0, n, chunk):
        block = rec.signal.read(a, a + chunk)
        yield from analyze(det.push(block))
        if progress is not None:
            progress(block.size)
    yield from analyze(det.finish())
    if pending:
        yield from attach_estimates(pending, predictor)


def _shift(b: Burst, offset: int) -> Burst:
    return replace(
        b,
        start=b.start + offset,
        stop=b.stop + offset,
        core_start=b.core_start + offset,
        core_stop=b.core_stop + offset,
        context_start=b.context_start + offset,
    )
