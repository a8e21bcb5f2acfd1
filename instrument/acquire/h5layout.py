"""The layout of an angvel HDF5 recording (docs/recording.md): names, row types of the
tables, and the run metadata a file carries. Writing is :mod:`angvel.instrument.acquire.runfile`,
reading :mod:`angvel.instrument.acquire.recording`.
"""

from __future__ import annotations

import platform
import subprocess
import uuid
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from angvel.instrument import __version__
from angvel.instrument.signal.detector import DetectorSettings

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
    rig configuration (dict); processing: worker settings; versions: software versions;
    model_identity: the model's ``{"name", "sha256"}`` (its card's name and the SHA-256 of its
    .onnx file; None without a model).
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
    model_identity: dict | None = None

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
