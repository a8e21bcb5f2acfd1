"""``angvel daemon``: the live path headless, until SIGTERM or SIGINT (docs/daemon.md).

- Records into a directory, rotating files by size or age (``[recording]`` of the rig, or
  the command line). At start it clears the writer flags that a killed writer (a previous
  daemon killed with ``kill -9``, a power cut) left in recordings of that directory, so plain
  HDF5 tools open them (:func:`~angvel.instrument.acquire.repair.repair_directory`, one log
  line per such file).
- Logs JSON lines (one object per record: time, level, logger, message, and the exception
  when there is one) to stderr — the journal under systemd.
- Writes a status file every second, atomically (a temporary file in the same folder, fsync,
  rename): state, sample rate achieved, bursts/s, acceptance, overruns, lost samples, last
  estimates, last error (see :meth:`LiveSession.status`).
- On SIGTERM / SIGINT it stops within 2 s with every file flushed and closed, writes a
  final status (state ``stopped``) and exits 0.
- A fatal error (the DAQ cannot be opened or is lost for good, the fit processes die) is
  logged, written to the status file (state ``failed``) and ends the daemon with exit status 1.
  A recording failure is not fatal: processing and the status file go on; ``recorder.error``
  says what happened.
"""

from __future__ import annotations

import json
import logging
import os
import signal as os_signal
import sys
import threading
import time
import traceback
from dataclasses import replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, TextIO

from angvel.drivers.daq.base import DaqDriver
from angvel.instrument.acquire.repair import repair_directory
from angvel.instrument.acquire.rig import RigConfig
from angvel.instrument.acquire.session import LiveSession, recording_settings_for
from angvel.instrument.errors import AngvelError

log = logging.getLogger("angvel.daemon")

#: How long the daemon gives the session to stop (s); the promise is 2 s in all.
STOP_TIMEOUT_S = 1.8


class JsonLineFormatter(logging.Formatter):
    """Formats a log record as one JSON object per line: ``time`` (ISO 8601 UTC), ``level``,
    ``logger``, ``message``, ``pid``, ``thread`` and ``exception`` (traceback text) if any;
    fields given with ``extra={"fields": {...}}`` are merged in."""

    def format(self, record: logging.LogRecord) -> str:
        """One JSON line for ``record``."""
        obj: dict[str, Any] = {
            "time": datetime.fromtimestamp(record.created, timezone.utc).isoformat(timespec="milliseconds"),
            "level": record.levelname.lower(),
            "logger": record.name,
            "message": record.getMessage(),
            "pid": record.process,
            "thread": record.threadName,
        }
        fields = getattr(record, "fields", None)
        if isinstance(fields, dict):
            obj.update(fields)
        if record.exc_info:
            obj["exception"] = "".join(traceback.format_exception(*record.exc_info)).rstrip()
        return json.dumps(obj, default=str)


def write_status_atomically(path: Path, status: dict) -> None:
    """Write ``status`` as JSON to ``path`` so a reader sees the old or the new file, never a
    partial one: temporary file in the same folder, fsync, rename. Raises OSError."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    data = (json.dumps(status, indent=1, default=str) + "\n").encode()
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def run_daemon(
    rig: RigConfig,
    *,
    driver: DaqDriver,
    record_dir: Path | None = None,
    status_file: Path | None = None,
    log_stream: TextIO | None = None,
    stop_event: threading.Event | None = None,
    status_interval_s: float = 1.0,
    log_interval_s: float = 60.0,
) -> int:
    """Run the daemon on ``rig`` until ``stop_event`` is set or SIGTERM/SIGINT arrives (when
    called from the main thread). Returns the exit status: 0 after a clean stop, 1 after a
    fatal error or a stop that overran its deadline.

    driver: the rig's DAQ driver, closed (``angvel daemon`` makes it with
    :func:`angvel.drivers.compose.build_rig`); the session opens and closes it.
    record_dir: record here (default: the rig's ``recording.directory``; neither: no
    recording); status_file: where to write the status every ``status_interval_s`` seconds;
    log_stream: where JSON log lines go (default stderr).
    """
    stop = stop_event or threading.Event()
    handler = logging.StreamHandler(log_stream or sys.stderr)
    handler.setFormatter(JsonLineFormatter())
    root = logging.getLogger()
    old_level = root.level
    root.addHandler(handler)
    root.setLevel(logging.INFO)
    previous: dict = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (os_signal.SIGTERM, os_signal.SIGINT):
            previous[sig] = os_signal.signal(sig, lambda signum, _frame: _on_signal(signum, stop))
    try:
        return _serve(rig, driver, record_dir, status_file, stop, status_interval_s, log_interval_s)
    finally:
        for sig, h in previous.items():
            os_signal.signal(sig, h)
        root.removeHandler(handler)
        root.setLevel(old_level)
        handler.flush()


def _on_signal(signum: int, stop: threading.Event) -> None:
    if not stop.is_set():
        log.info("received %s: stopping", os_signal.Signals(signum).name)
    stop.set()


def _serve(
    rig: RigConfig,
    driver: DaqDriver,
    record_dir: Path | None,
    status_file: Path | None,
    stop: threading.Event,
    status_interval_s: float,
    log_interval_s: float,
) -> int:
    directory = record_dir or (Path(rig.recording.directory) if rig.recording.directory else None)
    record = None
    if directory is not None:
        directory.mkdir(parents=True, exist_ok=True)
        repair_directory(directory, log)  # files a killed writer left: plain HDF5 readers refuse them
        record = recording_settings_for(rig, directory=directory)
    else:
        log.warning("no recording directory (--record-dir or [recording] directory): results are not recorded")
    from angvel.instrument.regress.flowcal import FlowCalibrationSettings

    # a stated flow about one axis is simulated at start, so that the run check expects its
    # share of uncertain estimates (instrument/regress/flowcal.py)
    session = LiveSession(rig, driver=driver, record=record,
                          flow_calibration=FlowCalibrationSettings.for_user())
    status_path = Path(status_file) if status_file is not None else None

    def publish_status(extra: dict | None = None) -> None:
        if status_path is None:
            return
        st = session.status()
        if extra:
            st.update(extra)
        try:
            write_status_atomically(status_path, st)
        except OSError as exc:
            log.error("cannot write the status file %s: %s", status_path, exc)

    log.info("daemon starting", extra={"fields": {"rig": rig.name, "driver": rig.daq.driver,
                                                  "record_dir": str(directory) if directory else None}})
    try:
        session.start()
    except AngvelError as exc:
        log.error("fatal: the run could not start: %s", exc, exc_info=exc)
        publish_status({"state": "failed", "last_error": str(exc)})
        print(f"angvel daemon: fatal: {exc}", file=sys.stderr, flush=True)
        return 1
    log.info("running", extra={"fields": {"fs_hz": session.fs, "recording": str(session.recorder.path)
                                          if session.recorder else None}})
    code = 0
    last_log = time.monotonic()
    recorder_failed_logged = False
    while not stop.wait(status_interval_s):
        publish_status()
        rec = session.recorder
        if rec is not None and rec.error is not None and not recorder_failed_logged:
            log.error("recording stopped: %s (processing goes on)", rec.error)
            recorder_failed_logged = True
        if session.wait(0.0001):
            err = session.failed
            log.error("fatal: %s", err or "the DAQ stopped", exc_info=err if isinstance(err, BaseException) else None)
            code = 1
            break
        if time.monotonic() - last_log >= log_interval_s:
            last_log = time.monotonic()
            st = session.status()
            log.info("status", extra={"fields": {k: st[k] for k in ("rates", "overruns", "lost_samples")}
                                      | {"processing": st["processing"]}})
    t0 = time.monotonic()
    in_time = session.stop(STOP_TIMEOUT_S)
    took = time.monotonic() - t0
    if not in_time:
        log.error("the run did not stop within %.1f s (took %.2f s)", STOP_TIMEOUT_S, took)
        code = 1
    publish_status({"stop_s": took})
    if session.failed is not None and code == 0:
        code = 1
    if code:
        print(f"angvel daemon: fatal: {session.failed or 'stop overran its deadline'}", file=sys.stderr, flush=True)
    log.info("daemon stopped", extra={"fields": {"exit_status": code, "stop_s": round(took, 3)}})
    return code


def with_overrides(rig: RigConfig, *, rotate_mb: float | None = None, rotate_minutes: float | None = None) -> RigConfig:
    """The rig with rotation settings from the command line (None: keep the rig's)."""
    rec = rig.recording
    if rotate_mb is not None:
        rec = replace(rec, rotate_mb=rotate_mb)
    if rotate_minutes is not None:
        rec = replace(rec, rotate_minutes=rotate_minutes)
    return replace(rig, recording=rec)
