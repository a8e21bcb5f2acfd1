"""The abstract DMD device: what the rest of angvel may ask of any DMD, real or simulated.

It speaks patterns, videos and playback states only: a :class:`~angvel.drivers.dmd.video.DmdVideo`
goes in, a device-neutral :class:`PlaybackStatus` comes out. What a particular controller has
to say besides (status registers, display modes, firmware) stays in its driver and reaches
the rest of angvel as text, through :meth:`DmdDevice.identity` and :meth:`DmdDevice.diagnostics`.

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
import dataclasses
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from enum import Enum
from typing import Any, Callable, Protocol, TypeVar, runtime_checkable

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


class PlaybackState(Enum):
    """What the device says its pattern sequence is doing."""

    STOPPED = "stopped"  #: not playing; a start begins at the first pattern
    PAUSED = "paused"  #: held on the current pattern; a start resumes there
    PLAYING = "playing"  #: the sequence runs


@dataclass(frozen=True)
class DmdIdentity:
    """Who the open device says it is: ``model``, ``port`` (where it was opened, e.g. the USB
    IDs) and ``firmware`` (as the device reports it; "" when it cannot say)."""

    model: str
    port: str = ""
    firmware: str = ""

    def __str__(self) -> str:
        text = self.model + (f" at {self.port}" if self.port else "")
        return text + (f", firmware {self.firmware}" if self.firmware else "")


@dataclass(frozen=True)
class ValidationReport:
    """The device's verdict on a configured sequence: ``ok`` (it may start; warnings allowed),
    ``errors`` and ``warnings`` as one phrase each."""

    ok: bool
    errors: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()

    def describe(self) -> str:
        """A one-line account of the errors and warnings."""
        parts = list(self.errors) or ["no error"]
        if self.warnings:
            parts.append("warnings: " + "; ".join(self.warnings))
        return "; ".join(parts)


@dataclass(frozen=True)
class PlaybackStatus:
    """What the device reports about playback.

    state: the sequence's :class:`PlaybackState`; healthy: False when the device reports a
    fault; detail: the driver's own account in one line ("" if none), for messages;
    validation: the verdict when the status was taken right after an upload's validation.
    """

    state: PlaybackState
    healthy: bool = True
    detail: str = ""
    validation: ValidationReport | None = None

    @property
    def running(self) -> bool:
        """True when the sequence plays and the device reports no fault."""
        return self.state is PlaybackState.PLAYING and self.healthy

    def __str__(self) -> str:
        text = self.state.value + ("" if self.healthy else ", device fault")
        return text + (f" ({self.detail})" if self.detail else "")


class DmdDevice(abc.ABC):
    """A DMD that plays :class:`~angvel.drivers.dmd.video.DmdVideo` sequences.

    Subclasses implement :attr:`constraints` and the hooks ``_do_open``, ``_do_close``,
    ``_do_configure``, ``_do_validate``, ``_do_playback`` and ``_do_status``, and may override
    ``_do_identity`` and ``_do_diagnostics``. A hook that raises a
    :class:`~angvel.drivers.dmd.errors.DmdError` other than a validation refusal moves the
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
    def _do_validate(self) -> ValidationReport:
        """Have the device validate its configuration; return its verdict."""

    @abc.abstractmethod
    def _do_playback(self, state: PlaybackState) -> None:
        """Play (start or resume), pause or stop the sequence and confirm the read-back."""

    @abc.abstractmethod
    def _do_status(self) -> PlaybackStatus:
        """Read the playback status (``validation`` left None)."""

    def _do_identity(self) -> DmdIdentity:
        """The open device's identity; by default only the driver's class name."""
        return DmdIdentity(type(self).__name__)

    def _do_diagnostics(self) -> dict[str, str]:
        """Driver-specific detail of the open device, label → text; by default none."""
        return {}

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
                report = self._do_validate()
                if not report.ok:
                    raise DmdValidationError(
                        "the DMD rejected the sequence on validation: " + report.describe(), report
                    )
                self._do_playback(PlaybackState.PLAYING)
                status = self._do_status()
                if not status.running:
                    raise DmdStateError(f"playback did not start: device reports {status}")
                self._state = DmdState.RUNNING
                return dataclasses.replace(status, validation=report)

            return self._guard(job)

    def upload(self, video: DmdVideo) -> PlaybackStatus:
        """Configure, validate and start ``video`` and confirm by status that it plays.

        Raises DmdParameterError before anything is sent if the video does not suit the
        device; DmdValidationError (with the :class:`ValidationReport`) if the device refuses it;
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
                self._do_playback(PlaybackState.PLAYING)
                return self._do_status()

            status = self._guard(job)
            self._state = DmdState.RUNNING if status.running else DmdState.CONFIGURED
            return status

    def pause(self) -> None:
        """Pause the running sequence (a later start resumes on the current pattern)."""
        with self._lock:
            self._require(DmdState.RUNNING)
            self._guard(lambda: self._do_playback(PlaybackState.PAUSED))
            self._state = DmdState.PAUSED

    def stop(self) -> None:
        """Stop the sequence (a later start begins from the first pattern)."""
        with self._lock:
            self._require(DmdState.IDLE, DmdState.CONFIGURED, DmdState.RUNNING, DmdState.PAUSED)
            self._guard(lambda: self._do_playback(PlaybackState.STOPPED))
            if self._state is not DmdState.IDLE:
                self._state = DmdState.CONFIGURED

    def status(self) -> PlaybackStatus:
        """Read the device's playback status."""
        with self._lock:
            self._require(DmdState.IDLE, DmdState.CONFIGURED, DmdState.RUNNING, DmdState.PAUSED)
            return self._guard(self._do_status)

    def identity(self) -> DmdIdentity:
        """Who the open device says it is (may talk to the device)."""
        with self._lock:
            self._require(DmdState.IDLE, DmdState.CONFIGURED, DmdState.RUNNING, DmdState.PAUSED)
            return self._guard(self._do_identity)

    def diagnostics(self) -> dict[str, str]:
        """The driver's own detail on the open device as label → text (e.g. controller status
        registers), for a person to read: callers show it, they do not parse it. Empty when
        the driver has nothing to add. May talk to the device."""
        with self._lock:
            self._require(DmdState.IDLE, DmdState.CONFIGURED, DmdState.RUNNING, DmdState.PAUSED)
            return dict(self._guard(self._do_diagnostics))


@runtime_checkable
class VideoPort(Protocol):
    """The ``[display]`` device: the DMD's video port, which shows a video's frames where the
    DMD reads them (:class:`angvel.drivers.dmd.qt_video.QtVideoPort`: a screen). What a
    hardware validation rig asks of it: ``open`` (show a dark frame), ``play`` (show the
    video's frames in time; returns what was shown), ``close`` (idempotent)."""

    def open(self) -> None:
        """Open the port, showing a dark frame."""

    def play(self, video: DmdVideo) -> Any:
        """Show ``video``'s frames; returns a record of what was shown."""

    def close(self) -> None:
        """Close the port (idempotent)."""
