"""The recorder: a ring consumer and a results-bus subscriber that writes HDF5 recordings.

It reads raw samples from the ring with its own cursor — so the raw signal is recorded even
when processing is overloaded — and results from the bus with policy *block* (a result is
never dropped from a recording; the publisher waits and raises alarms if the recorder lags).
Every ``flush_interval_s`` it flushes (``RunFile.flush``: data, then the progress row, then
fsync). Nothing is held in memory beyond one read chunk and one batch of results (written every
:data:`RESULT_BATCH` results or :data:`RESULT_BATCH_S` s, and at every flush).

Files are rotated by size or age when asked (the daemon): the current file is closed
complete and the next part starts at the next sample, with ``first_index`` saying where.

Failures: before each flush the free space is checked; below ``min_free_bytes`` the recorder
stops cleanly (the file is closed normally, ``progress.state`` = failed with the message). A
write error (disk full anyway, I/O error) also stops it: the file keeps everything up to the
last flush (see :class:`~angvel.instrument.acquire.runfile.GuardedFile`). Either way the recorder
leaves the ring and the bus, so processing goes on, and its error is in the log and in
:meth:`Recorder.status`.
"""

from __future__ import annotations

import logging
import shutil
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from angvel.instrument.acquire.bus import FullPolicy, ResultsBus, Subscription
from angvel.instrument.acquire.errors import RecorderError
from angvel.instrument.acquire.h5layout import RunMetadata
from angvel.instrument.acquire.runfile import RunFile
from angvel.instrument.acquire.results import LiveResult, LostSamples
from angvel.instrument.acquire.ring import RingBuffer, RingRead
from angvel.instrument.acquire.state import FINAL_STATES, RunState, StateMachine
from angvel.instrument.checks import integer, positive_float
from angvel.instrument.errors import ParameterError

log = logging.getLogger(__name__)


#: Results are written in batches of this many (or after RESULT_BATCH_S, s, whichever is first).
RESULT_BATCH = 256
RESULT_BATCH_S = 0.25


@dataclass(frozen=True)
class RecordingSettings:
    """Where and how to record.

    path: one file (``measure --record FILE``); directory: a folder for files named by the
    run (the daemon) — give exactly one. prefix: file-name prefix in a directory;
    flush_interval_s: seconds between flushes; rotate_bytes / rotate_s: start a new file past
    this size (bytes) or age (s), None = never; min_free_bytes: stop recording cleanly when
    the disk has less free space; fsync: fsync after each flush; results_capacity: results
    queued from the bus before the publisher waits; read_chunk: samples per ring read;
    alarm_after_s: the publisher's wait per alarm when the recorder lags.
    """

    path: Path | None = None
    directory: Path | None = None
    prefix: str = "angvel"
    flush_interval_s: float = 1.0
    rotate_bytes: int | None = None
    rotate_s: float | None = None
    min_free_bytes: int = 64 << 20
    fsync: bool = True
    results_capacity: int = 4096
    read_chunk: int = 1 << 16
    alarm_after_s: float = 1.0

    def __post_init__(self) -> None:
        if (self.path is None) == (self.directory is None):
            raise ParameterError("recording needs exactly one of path (a file) or directory")
        positive_float("flush_interval_s", self.flush_interval_s)
        positive_float("alarm_after_s", self.alarm_after_s)
        if self.rotate_bytes is not None and integer("rotate_bytes", self.rotate_bytes) < 1 << 20:
            raise ParameterError(f"rotate_bytes must be >= 1 MiB, got {self.rotate_bytes}")
        if self.rotate_s is not None:
            positive_float("rotate_s", self.rotate_s)
        if integer("min_free_bytes", self.min_free_bytes) < 0:
            raise ParameterError(f"min_free_bytes must be >= 0, got {self.min_free_bytes}")
        for name in ("results_capacity", "read_chunk"):
            if integer(name, getattr(self, name)) < 1:
                raise ParameterError(f"{name} must be >= 1, got {getattr(self, name)}")

    def file_for(self, meta: RunMetadata, part: int) -> Path:
        """The file name of ``part`` of the run ``meta``."""
        if self.path is not None:
            p = Path(self.path)
            return p if part == 0 else p.with_name(f"{p.stem}_p{part:03d}{p.suffix or '.h5'}")
        assert self.directory is not None
        stem = meta.group_name.removeprefix("run_")
        return Path(self.directory) / f"{self.prefix}_{stem}_p{part:03d}.h5"


class Recorder:
    """Writes one run to HDF5 from ``ring`` and ``bus`` (see the module docstring).

    meta: the run's metadata; encoding: "float32" or "float64" (see :class:`RunFile`);
    slots, n_features, n_reparam: result row shape; start_index: first run index to record.
    The ring consumer and the bus subscription are attached at construction.
    """

    def __init__(
        self,
        ring: RingBuffer,
        bus: ResultsBus,
        settings: RecordingSettings,
        meta: RunMetadata,
        *,
        encoding: str,
        slots: int,
        n_features: int,
        n_reparam: int,
        start_index: int = 0,
    ) -> None:
        self.settings = settings
        self.meta = meta
        self.encoding = encoding
        self._shape = (slots, n_features, n_reparam)
        self.bus = bus
        self._cursor = ring.consumer("recorder", start=start_index)
        self._sub: Subscription = bus.subscribe(
            "recorder",
            settings.results_capacity,
            FullPolicy.BLOCK,
            alarm_after_s=settings.alarm_after_s,
            on_alarm=self._alarm,
        )
        self.sm = StateMachine("recorder")
        self.error: BaseException | None = None
        self.files: list[Path] = []
        self.alarms = 0
        self.results_written = 0
        self.raw_written = 0
        self.flushes = 0
        self.flushed_index = start_index  # run index up to which raw samples are flushed
        self.bytes_closed = 0  # bytes of files already closed
        self._file: RunFile | None = None
        self._part = 0
        self._next_index = start_index
        self._gaps_until = start_index
        self._abort = threading.Event()
        self._pending: list = []  # bus messages taken, not yet written (at most RESULT_BATCH + 512)
        self._pending_since = 0.0
        self._thread: threading.Thread | None = None
        self._stage = np.empty(settings.read_chunk, dtype=np.float64)

    @property
    def state(self) -> RunState:
        """The recorder's :class:`RunState`."""
        return self.sm.state

    @property
    def path(self) -> Path | None:
        """The file being written (or the last one)."""
        return self.files[-1] if self.files else None

    def start(self) -> None:
        """Create the first file (raises RecorderError if it cannot be created) and start the thread."""
        self.sm.move(RunState.STARTING)
        try:
            self._open_part()
        except BaseException as exc:
            self._fail(exc)
            raise
        self._thread = threading.Thread(target=self._run, name="angvel-recorder", daemon=True)
        self.sm.move(RunState.RUNNING)
        self._thread.start()

    def finish(self, timeout_s: float) -> bool:
        """After the ring is closed and the bus ended: wait at most ``timeout_s`` (s) for the
        recorder to write what is left and close its file. Past the deadline it closes the
        file with what it has (``progress.complete`` = 0). Returns True if it finished in time."""
        self.sm.move_if({RunState.RUNNING, RunState.STARTING}, RunState.STOPPING)
        if self._thread is None:
            self.sm.move_if({RunState.STOPPING, RunState.IDLE}, RunState.STOPPED)
            return True
        self._thread.join(positive_float("timeout_s", timeout_s))
        if self._thread.is_alive():
            self._abort.set()
            self._sub.close()
            self._thread.join(5.0)
            return False
        return True

    def status(self) -> dict:
        """State, current file, bytes, samples and results written, flushes, alarms, error."""
        f = self._file
        size = self.bytes_closed
        if f is not None:
            try:
                size += f.size_bytes()
            except (OSError, ValueError):
                pass
        return {
            "state": self.sm.state.value,
            "path": str(self.path) if self.path else None,
            "files": [str(p) for p in self.files],
            "bytes": size,
            "raw_samples": self.raw_written,
            "results": self.results_written,
            "flushes": self.flushes,
            "flushed_samples": self.flushed_index,
            "alarms": self.alarms,
            "overruns": self._cursor.overruns,
            "lost_samples": self._cursor.lost_samples,
            "error": str(self.error) if self.error else None,
        }

    # -- thread -------------------------------------------------------------------------------

    def _alarm(self, sub: Subscription, waited: float) -> None:
        self.alarms += 1
        log.warning("recorder is %.1f s behind on results; processing waits for it", waited)

    def _open_part(self) -> None:
        path = self.settings.file_for(self.meta, self._part)
        slots, n_features, n_reparam = self._shape
        self._file = RunFile(
            path,
            self.meta,
            part=self._part,
            first_index=self._next_index,
            encoding=self.encoding,
            slots=slots,
            n_features=n_features,
            n_reparam=n_reparam,
            fsync=self.settings.fsync,
        )
        self.files.append(path)
        log.info("recording to %s (part %d, first sample %d)", path, self._part, self._next_index)

    def _run(self) -> None:
        try:
            complete = self._loop()
            self._write_pending(force=True)
            f, self._file = self._file, None
            if f is not None:
                f.close("stopped", complete=complete)
                self.bytes_closed += _size(f.path)
                self.flushes += 1
                self.flushed_index = f.first_index + f.n_raw
            self.sm.move_if({RunState.RUNNING}, RunState.STOPPING)
            self.sm.move(RunState.STOPPED)
        except BaseException as exc:
            self._fail(exc)

    def _loop(self) -> bool:
        s = self.settings
        next_flush = time.monotonic() + s.flush_interval_s
        raw_done = False
        while not self._abort.is_set():
            now = time.monotonic()
            if not raw_done:
                wait = min(0.1, max(0.01, next_flush - now))
                # half a read chunk per write (or what came within the wait): at 1 MS/s the
                # recorder then writes ~30 times a second instead of once per DAQ frame
                r = self._cursor.read_into(self._stage, wait, min_samples=max(1, self._stage.size // 2))
                if r is not None:
                    self._store(r)
                    raw_done = r.end_of_stream
            else:
                msg = self._sub.get(0.1)
                if msg is not None:
                    self._take([msg])
            self._take(self._sub.drain(512))
            self._write_pending()
            now = time.monotonic()
            if now >= next_flush:
                self._write_pending(force=True)
                self._flush()
                next_flush = now + s.flush_interval_s
            if raw_done and self._sub.exhausted:
                self._write_pending(force=True)
                return True
            if self._rotation_due(now):
                self._write_pending(force=True)
                self._rotate()
        return False

    def _store(self, r: RingRead) -> None:
        f = self._file
        assert f is not None
        if r.overrun is not None:
            lost = r.overrun
            log.error("recorder fell behind: run samples %d..%d (%d) not recorded", lost.start, lost.stop, lost.n_samples)
            self._check_position(lost.start)
            f.append_filler(lost.n_samples)
            f.append_lost(lost.start, lost.stop, "recorder", lost.reason)
            self._next_index = lost.stop
        for g in r.gaps:
            if g.stop > self._gaps_until:
                f.append_lost(g.start, g.stop, "daq", g.reason)
                self._gaps_until = g.stop
        if r.samples.size:
            self._check_position(r.first_index)
            f.append_raw(r.samples)
            self._next_index = r.stop_index
            self.raw_written += int(r.samples.size)

    def _check_position(self, index: int) -> None:
        f = self._file
        assert f is not None
        expected = f.first_index + f.n_raw
        if index != expected:
            raise RecorderError(f"recorder: sample {index} would be stored at run index {expected} (bug)")

    def _take(self, messages: list) -> None:
        """Queue bus messages for the next results write (:meth:`_write_pending`)."""
        if messages:
            if not self._pending:
                self._pending_since = time.monotonic()
            self._pending.extend(messages)

    def _write_pending(self, force: bool = False) -> None:
        """Write the queued results once :data:`RESULT_BATCH` have come or the oldest waited
        :data:`RESULT_BATCH_S` (every flush, rotation and the end force it): a table append costs
        the same for one row as for hundreds, and at hundreds of bursts a second one append per
        loop was a fifth of a core."""
        if not self._pending:
            return
        if force or len(self._pending) >= RESULT_BATCH or time.monotonic() - self._pending_since >= RESULT_BATCH_S:
            messages, self._pending = self._pending, []
            self._handle(messages)

    def _handle(self, messages: list) -> None:
        if not messages:
            return
        f = self._file
        assert f is not None
        batch: list[LiveResult] = []
        for msg in messages:
            if isinstance(msg, LiveResult):
                batch.append(msg)
            elif isinstance(msg, LostSamples):
                f.append_lost(msg.start, msg.stop, msg.kind, msg.reason)
        f.append_results(batch, self.meta.fs_hz)
        self.results_written += len(batch)

    def _flush(self) -> None:
        f = self._file
        assert f is not None
        folder = f.path.parent
        try:
            free = shutil.disk_usage(folder).free
        except OSError as exc:
            raise RecorderError(f"cannot check free space on {folder}: {exc}") from exc
        if free < self.settings.min_free_bytes:
            raise RecorderError(
                f"disk almost full: {free / 2**20:.1f} MiB free on {folder}, below the reserve of "
                f"{self.settings.min_free_bytes / 2**20:.0f} MiB; recording stopped"
            )
        f.flush()
        self.flushes += 1
        self.flushed_index = f.first_index + f.n_raw

    def _rotation_due(self, now: float) -> bool:
        s = self.settings
        f = self._file
        if f is None or f.n_raw == 0:
            return False
        if s.rotate_s is not None and now - f.opened_monotonic >= s.rotate_s:
            return True
        return s.rotate_bytes is not None and f.size_bytes() >= s.rotate_bytes

    def _rotate(self) -> None:
        f = self._file
        assert f is not None
        f.close("rotated", complete=True)
        self.bytes_closed += _size(f.path)
        self.flushes += 1
        self.flushed_index = f.first_index + f.n_raw
        self._file = None
        self._part += 1
        self._open_part()

    def _fail(self, exc: BaseException) -> None:
        self.error = exc
        log.error("recorder stopped: %s (processing goes on)", exc)
        self._sub.close()
        self.bus.unsubscribe(self._sub)
        self._cursor.close()
        f, self._file = self._file, None
        if f is not None:
            try:
                f.close("failed", error=str(exc), complete=False)
            except RecorderError as exc2:
                log.error("recorder: closing %s after the failure: %s", f.path, exc2)
            self.bytes_closed += _size(f.path)
        if self.sm.state not in FINAL_STATES:
            self.sm.move(RunState.FAILED)


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:
        return 0
