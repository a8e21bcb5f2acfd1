"""The abstract DMD device: what the rest of angvel may ask of any DMD, real or simulated.

Public methods check their input and the device state, keep the state machine, and then
call the ``_do_*`` hooks that a concrete driver implements (template methods). "Upload" means
the whole job: the video is prepared, the device configured and validated, playback started
and confirmed by a status read. Uploading is slow (hundreds of ms on hardware), so
:meth:`DmdDevice.begin_upload` runs it on the device's own worker thread and returns a
:class:`concurrent.futures.Future`; bad input is still refused at once, in the caller's thread,
before anything is sent.
"""

from __future__ import annotations

import abc
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from enum import Enum
from typing import Any, Callable, TypeVar

from angvel.drivers.dmd.commands import (
    DisplayMode,
    HardwareStatus,
    MainStatus,
    SequenceAction,
    ValidationResult,
)
from angvel.drivers.dmd.errors import DmdError, DmdParameterError, DmdStateError, DmdValidationError
from angvel.drivers.dmd.sequence import PatternSequence
from angvel.drivers.dmd.video import DmdVideo

T = TypeVar("T")


@dataclass(frozen=True)
class DmdConstraints:
    """What a DMD device can do.

    columns, rows: mirror array size; planes_per_frame: binary planes per video frame;
    video_rate_hz: video-port frame rate, Hz; max_lut_entries: pattern LUT size;
    max_binary_rate_hz: fastest binary frame rate from the video port, Hz.
    """

    columns: int
    rows: int
    planes_per_frame: int
    video_rate_hz: float
    max_lut_entries: int
    max_binary_rate_hz: float


class DmdState(Enum):
    """Driver-side state of a DMD device."""

    CLOSED = "closed"
    IDLE = "idle"
    CONFIGURED = "configured"
    RUNNING = "running"
    PAUSED = "paused"
    FAILED = "failed"


@dataclass(frozen=True)
class PlaybackStatus:
    """What the device reports about playback.

    sequence: the start/stop read-back; main, hardware: status registers; display_mode;
    validation: the last validation result when the status was taken right after one.
    """

    sequence: SequenceAction
    main: MainStatus
    hardware: HardwareStatus
    display_mode: DisplayMode
    validation: ValidationResult | None = None

    @property
    def running(self) -> bool:
        """True when the sequence is started, the sequencer runs and no hardware error is set."""
        return (
            self.sequence == SequenceAction.START
            and self.main.sequencer_running
            and self.hardware.healthy
        )


def describe_validation(result: ValidationResult) -> str:
    """A one-line account of a validation result's errors and warnings."""
    parts = list(result.errors) or ["no error"]
    if result.warnings:
        parts.append("warnings: " + "; ".join(result.warnings))
    return "; ".join(parts)


class DmdDevice(abc.ABC):
    """A DMD that plays :class:`~angvel.drivers.dmd.video.DmdVideo` sequences.

    Subclasses implement :attr:`constraints` and the hooks ``_do_open``, ``_do_close``,
    ``_do_configure``, ``_do_validate``, ``_do_sequence`` and ``_do_status``. A hook that
    raises a :class:`~angvel.drivers.dmd.errors.DmdError` other than a validation refusal moves the
    device to ``FAILED``; :meth:`close` and a new :meth:`open` recover.
    """

    def __init__(self) -> None:
        self._state = DmdState.CLOSED
        self._lock = threading.RLock()
        self._executor: ThreadPoolExecutor | None = None

    # --- to implement -------------------------------------------------------------------------

    @property
    @abc.abstractmethod
    def constraints(self) -> DmdConstraints:
        """The device's :class:`DmdConstraints`."""

    @abc.abstractmethod
    def _do_open(self) -> None:
        """Connect and bring the device to a known, awake state."""

    @abc.abstractmethod
    def _do_close(self) -> None:
        """Disconnect."""

    @abc.abstractmethod
    def _do_configure(self, sequence: PatternSequence) -> None:
        """Configure ``sequence`` (already checked) on the device, sequence stopped."""

    @abc.abstractmethod
    def _do_validate(self) -> ValidationResult:
        """Have the device validate its configuration; return the decoded result."""

    @abc.abstractmethod
    def _do_sequence(self, action: SequenceAction) -> None:
        """Start, pause or stop the sequence and confirm the read-back."""

    @abc.abstractmethod
    def _do_status(self) -> PlaybackStatus:
        """Read the playback status."""

    # --- public interface ----------------------------------------------------------------------

    @property
    def state(self) -> DmdState:
        """The current :class:`DmdState`."""
        return self._state

    def _guard(self, fn: Callable[[], T]) -> T:
        try:
            return fn()
        except DmdValidationError:
            self._state = DmdState.CONFIGURED
            raise
        except DmdError:
            self._state = DmdState.FAILED
            raise

    def _require(self, *allowed: DmdState) -> None:
        if self._state not in allowed:
            raise DmdStateError(
                f"DMD is {self._state.value}; this needs one of {', '.join(s.value for s in allowed)}"
            )

    def open(self) -> None:
        """Connect to the device. Raises DmdNotFoundError if it is absent, DmdUsbError on a
        USB failure (the device then stays closed). Opening a device that is not closed does
        nothing (a FAILED device must be closed first)."""
        with self._lock:
            if self._state is not DmdState.CLOSED:
                return
            self._do_open()  # on failure nothing is open: the state stays CLOSED
            self._state = DmdState.IDLE

    def close(self) -> None:
        """Disconnect (waits for a running upload first). Closing a closed device does nothing."""
        # Let a pending upload finish before taking the lock it needs.
        executor, self._executor = self._executor, None
        if executor is not None:
            executor.shutdown(wait=True)
        with self._lock:
            if self._state is DmdState.CLOSED:
                return
            try:
                self._do_close()
            finally:
                self._state = DmdState.CLOSED

    def __enter__(self) -> "DmdDevice":
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def check_video(self, video: DmdVideo) -> PatternSequence:
        """Refuse a video this device cannot play (DmdParameterError naming the value):
        wrong frame size, too many LUT entries, or a sequence breaking the device's rules."""
        if not isinstance(video, DmdVideo):
            raise DmdParameterError(f"expected a DmdVideo, got {type(video).__name__}")
        c = self.constraints
        if video.shape != (c.rows, c.columns, 3):
            raise DmdParameterError(
                f"video frames are {video.shape}, this DMD needs ({c.rows}, {c.columns}, 3)"
            )
        seq = video.sequence
        if len(seq.entries) > c.max_lut_entries:
            raise DmdParameterError(
                f"{len(seq.entries)} LUT entries exceed this DMD's {c.max_lut_entries}"
            )
        if seq.video_rate_hz != c.video_rate_hz:
            raise DmdParameterError(
                f"video made for {seq.video_rate_hz:g} Hz, this DMD's video port runs at {c.video_rate_hz:g} Hz"
            )
        seq.check()
        return seq

    def _upload(self, sequence: PatternSequence) -> PlaybackStatus:
        with self._lock:
            self._require(DmdState.IDLE, DmdState.CONFIGURED, DmdState.RUNNING, DmdState.PAUSED)

            def job() -> PlaybackStatus:
                self._do_configure(sequence)
                self._state = DmdState.CONFIGURED
                result = self._do_validate()
                if not result.ok:
                    raise DmdValidationError(
                        "the DMD rejected the sequence on validation: "
                        + describe_validation(result),
                        result,
                    )
                self._do_sequence(SequenceAction.START)
                status = self._do_status()
                if not status.running:
                    raise DmdStateError(f"playback did not start: device reports {status}")
                self._state = DmdState.RUNNING
                return PlaybackStatus(
                    status.sequence, status.main, status.hardware, status.display_mode, result
                )

            return self._guard(job)

    def upload(self, video: DmdVideo) -> PlaybackStatus:
        """Configure, validate and start ``video`` and confirm by status that it plays.

        Raises DmdParameterError before anything is sent if the video does not suit the
        device; DmdValidationError (with the decoded result) if the device refuses it;
        DmdStateError if playback does not start; USB errors as DmdUsbError subclasses.
        """
        sequence = self.check_video(video)
        return self._upload(sequence)

    def begin_upload(self, video: DmdVideo) -> "Future[PlaybackStatus]":
        """Like :meth:`upload`, but on the device's worker thread: returns a Future whose
        ``result(timeout)`` gives the status or raises the upload's error. Bad input raises
        here, at once."""
        sequence = self.check_video(video)
        with self._lock:
            self._require(DmdState.IDLE, DmdState.CONFIGURED, DmdState.RUNNING, DmdState.PAUSED)
            if self._executor is None:
                self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="dmd-upload")
            return self._executor.submit(self._upload, sequence)

    def start(self) -> PlaybackStatus:
        """Start (or resume) the configured, validated sequence; returns the status."""
        with self._lock:
            self._require(DmdState.CONFIGURED, DmdState.PAUSED, DmdState.RUNNING)

            def job() -> PlaybackStatus:
                self._do_sequence(SequenceAction.START)
                return self._do_status()

            status = self._guard(job)
            self._state = DmdState.RUNNING if status.running else DmdState.CONFIGURED
            return status

    def pause(self) -> None:
        """Pause the running sequence (a later start resumes on the current pattern)."""
        with self._lock:
            self._require(DmdState.RUNNING)
            self._guard(lambda: self._do_sequence(SequenceAction.PAUSE))
            self._state = DmdState.PAUSED

    def stop(self) -> None:
        """Stop the sequence (a later start begins from the first pattern)."""
        with self._lock:
            self._require(DmdState.IDLE, DmdState.CONFIGURED, DmdState.RUNNING, DmdState.PAUSED)
            self._guard(lambda: self._do_sequence(SequenceAction.STOP))
            if self._state is not DmdState.IDLE:
                self._state = DmdState.CONFIGURED

    def status(self) -> PlaybackStatus:
        """Read the device's playback status."""
        with self._lock:
            self._require(DmdState.IDLE, DmdState.CONFIGURED, DmdState.RUNNING, DmdState.PAUSED)
            return self._guard(self._do_status)
