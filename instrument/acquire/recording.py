"""Reading angvel HDF5 recordings, and re-analyzing them offline with the live path's code.

:func:`open_recording` opens a recording — finished, still being written (SWMR), or left by
a writer that crashed or hit a full disk (it holds what was flushed; ``progress`` says how
much, and only that much is read). A file whose writer was killed keeps the writer flags in
its superblock: it opens here (an SWMR reader) but plain HDF5 readers refuse it until
``angvel recording repair`` (:mod:`angvel.instrument.acquire.repair`) clears them.
:func:`analyze_recording` runs the same streaming detector and the same fit call as the live
path over the recorded samples, with the recorded settings, so its results equal the live
ones. Layout: docs/recording.md.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from angvel.instrument.acquire.errors import RecordingFormatError
from angvel.instrument.acquire.h5layout import FORMAT_NAME, FORMAT_VERSION, STATUS_NAMES
from angvel.instrument.acquire.results import LiveResult, OmegaPredictor, flag_names
from angvel.instrument.errors import ParameterError
from angvel.instrument.signal.detector import Burst
from angvel.instrument.signal.presets import FitPreset

log = logging.getLogger(__name__)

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
        hint = ""
        if "already open for write" in str(exc):
            hint = (f"; its writer did not close it: if that writer is gone, `angvel recording repair {path}` "
                    "clears the flags")
        raise RecordingFormatError(f"{str(path)!r} cannot be opened as an HDF5 recording: {first}{hint}") from exc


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
    rec["flags"] = flag_names(int(r["flags"]))
    rec["flag_bits"] = int(r["flags"])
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
    schema_version: int | None = None,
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
    predictor: optional Ω regressor (batched like live); schema_version: feature schema to
    compute (default: the predictor's ``schema_id``, else the recorded one); progress: called
    with the number of samples consumed per chunk.

    With the defaults, the results of a complete, single-file recording equal the live ones
    (except ``latency_s``, which is None offline, and bursts that were ``skipped`` live, which
    are fitted here). A later part of a rotated run is analyzed as a signal of its own (the
    detector starts afresh at its first sample), so bursts near its start may differ.
    Raises RecordingFormatError for an unreadable file, ParameterError for a bad preset/scene.
    """
    # one implementation of the rules, shared with the pooled re-analysis (angvel analyze --workers)
    from angvel.instrument.acquire.offline import analysis_plan, analyze_recording_on

    rec = source if isinstance(source, Recording) else open_recording(source)
    own = not isinstance(source, Recording)
    try:
        plan = analysis_plan(rec, preset, scene, seed=seed, predictor=predictor, schema_version=schema_version)
        yield from analyze_recording_on(rec, plan, None, predictor=predictor, chunk=chunk, progress=progress,
                                        predict_batch=predict_batch)
    finally:
        if own:
            rec.close()


def _shift(b: Burst, offset: int) -> Burst:
    return replace(
        b,
        start=b.start + offset,
        stop=b.stop + offset,
        core_start=b.core_start + offset,
        core_stop=b.core_stop + offset,
        context_start=b.context_start + offset,
    )
