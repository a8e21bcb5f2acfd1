"""The protocol over any byte channel, and the driver adapter shared by the serial and USB drivers.

- :class:`ByteChannel`: what a transport offers (blocking read with timeout, write, close).
- :class:`FrameLink`: commands and frames of docs/daq-protocol.md over one channel.
- :class:`FramedDaqDriver`: the :class:`~angvel.drivers.daq.base.DaqDriver` hooks written once in
  terms of a link; a concrete driver only says how to open its channel.
"""

from __future__ import annotations

import logging
import time
from abc import abstractmethod
from collections import deque
from typing import Protocol

from angvel.drivers.daq.base import DaqConfig, DaqConstraints, DaqDriver, DaqIdentity, RawBlock
from angvel.drivers.daq.errors import (
    DaqCommandError,
    DaqConfigError,
    DaqIdentityError,
    DaqProtocolError,
    DaqTimeoutError,
)
from angvel.drivers.daq.protocol import (
    Capabilities,
    DataFrame,
    FrameParser,
    ReplyFrame,
    SampleFormat,
    command_line,
    parse_capabilities,
    parse_identity,
    parse_reply,
)

log = logging.getLogger(__name__)

#: Bytes asked of the channel per read.
READ_CHUNK = 1 << 16
#: DATA frames parsed but not yet handed out (a bound; a chunk rarely completes more).
MAX_PENDING_FRAMES = 4096


class ByteChannel(Protocol):
    """A byte transport to one device. ``read`` blocks at most ``timeout_s`` and returns b""
    on timeout; ``read``/``write`` raise DaqDisconnectedError when the device is gone."""

    description: str

    def read(self, max_bytes: int, timeout_s: float) -> bytes:
        """Up to ``max_bytes`` bytes, at least one unless the timeout (s) elapsed."""
        ...

    def write(self, data: bytes) -> None:
        """Send all of ``data``."""
        ...

    def close(self) -> None:
        """Release the transport; never raises."""
        ...


class FrameLink:
    """Commands and frames over a :class:`ByteChannel`.

    ``command_timeout_s``: how long to wait for a reply (s). Frames are parsed incrementally;
    DATA frames are queued (bounded) for :meth:`read_data_frame`.
    """

    def __init__(self, channel: ByteChannel, command_timeout_s: float = 2.0) -> None:
        self.channel = channel
        self.command_timeout_s = command_timeout_s
        self.parser = FrameParser()
        self._data: deque[DataFrame] = deque()
        self.discarded_frames = 0  # DATA frames dropped while waiting for a reply

    def _pump(self, timeout_s: float) -> list[DataFrame | ReplyFrame]:
        chunk = self.channel.read(READ_CHUNK, timeout_s)
        return self.parser.feed(chunk) if chunk else []

    def command(self, text: str, timeout_s: float | None = None) -> str:
        """Send one command and return the argument of its ``OK`` reply.

        DATA frames that arrive meanwhile are dropped (commands other than STOP and IDN? are
        only sent while idle). Raises DaqCommandError on ``ERR``, DaqTimeoutError if no reply
        came within the timeout (its message quotes any garbage received), DaqProtocolError on
        a malformed reply.
        """
        timeout = self.command_timeout_s if timeout_s is None else timeout_s
        self.parser.clear_garbage_excerpt()
        self.channel.write(command_line(text))
        deadline = time.monotonic() + timeout
        where = self.channel.description
        while True:
            while self._data:
                self._data.popleft()
                self.discarded_frames += 1
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                garbage = self.parser.garbage_excerpt
                seen = (
                    f"; it sent {garbage!r}, which is not a protocol frame"
                    if garbage
                    else "; it sent nothing"
                )
                raise DaqTimeoutError(f"{where}: no reply to {text!r} within {timeout:g} s{seen}")
            frames = self._pump(remaining)
            for k, frame in enumerate(frames):
                if isinstance(frame, DataFrame):
                    self.discarded_frames += 1
                    continue
                arg = parse_reply(text, frame.text, where)
                if arg is None:
                    log.warning("%s: ignoring stale reply %r while waiting for %r", where, frame.text, text)
                    continue
                self._queue(frames[k + 1 :])  # frames after the reply (data after START) are kept
                return arg

    def _queue(self, frames: list[DataFrame | ReplyFrame]) -> None:
        for frame in frames:
            if isinstance(frame, DataFrame):
                if len(self._data) >= MAX_PENDING_FRAMES:
                    raise DaqProtocolError(
                        f"{self.channel.description}: more than {MAX_PENDING_FRAMES} frames pending"
                    )
                self._data.append(frame)
            else:
                log.warning("%s: unexpected reply %r", self.channel.description, frame.text)

    def read_data_frame(self, timeout_s: float) -> DataFrame | None:
        """The next DATA frame, waiting at most ``timeout_s`` s; None on timeout. REPLY frames
        arriving unasked are logged and dropped."""
        deadline = time.monotonic() + timeout_s
        while not self._data:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._queue(self._pump(remaining))
        return self._data.popleft()

    def close(self) -> None:
        """Close the channel; never raises."""
        self.channel.close()
        self._data.clear()
        self.parser.reset()


class FramedDaqDriver(DaqDriver):
    """A DAQ that speaks docs/daq-protocol.md over some :class:`ByteChannel`.

    sample_format: "auto" (F32 if the device offers it, else I16), "f32" or "i16";
    command_timeout_s: how long to wait for each reply (s).
    """

    def __init__(self, sample_format: str = "auto", command_timeout_s: float = 2.0) -> None:
        super().__init__()
        fmt = str(sample_format).lower()
        if fmt not in ("auto", "f32", "i16"):
            raise DaqConfigError(f"sample_format must be 'auto', 'f32' or 'i16', got {sample_format!r}")
        self._format_choice = fmt
        self.command_timeout_s = command_timeout_s
        self._link: FrameLink | None = None
        self._caps: Capabilities | None = None
        self._format: SampleFormat | None = None

    @abstractmethod
    def _open_channel(self) -> ByteChannel:
        """Open the transport. Raises DaqPortError / DaqPortBusyError."""

    @property
    def link(self) -> FrameLink:
        """The open link. Raises DaqProtocolError when the link is closed."""
        if self._link is None:
            raise DaqProtocolError(f"{self._label()}: the link is closed")
        return self._link

    @property
    def capabilities(self) -> Capabilities | None:
        """What the device answered to ``CAP?`` (None when closed)."""
        return self._caps

    @property
    def sample_format(self) -> SampleFormat | None:
        """The sample format in use once configured."""
        return self._format

    def _do_open(self) -> tuple[DaqIdentity, DaqConstraints]:
        link = FrameLink(self._open_channel(), self.command_timeout_s)
        self._link = link
        port = link.channel.description
        try:
            idn = link.command("IDN?")
        except DaqTimeoutError as exc:
            garbage = link.parser.garbage_excerpt
            if garbage:
                raise DaqIdentityError(
                    f"{port}: the device answered {garbage!r} to 'IDN?', which is not the angvel "
                    "DAQ protocol (docs/daq-protocol.md); is this the right port?"
                ) from exc
            raise DaqIdentityError(
                f"{port}: no answer to 'IDN?' within {self.command_timeout_s:g} s; "
                "is a DAQ of the angvel protocol connected and powered?"
            ) from exc
        except DaqProtocolError as exc:
            raise DaqIdentityError(f"{port}: answer to 'IDN?' is not of our protocol: {exc}") from exc
        except DaqCommandError as exc:
            raise DaqIdentityError(f"{port}: the device refused 'IDN?': {exc.reason}") from exc
        identity = parse_identity(idn, port)
        link.command("STOP")  # a device left streaming by an earlier session goes idle
        self._caps = parse_capabilities(link.command("CAP?"), port)
        return identity, self._caps.constraints

    def _do_close(self) -> None:
        if self._link is not None:
            self._link.close()
        self._link = None
        self._caps = None

    def _choose_format(self) -> SampleFormat:
        assert self._caps is not None
        offered = self._caps.formats
        if self._format_choice == "auto":
            return SampleFormat.F32 if SampleFormat.F32 in offered else offered[0]
        fmt = SampleFormat[self._format_choice.upper()]
        if fmt not in offered:
            raise DaqConfigError(
                f"{self._device_name()} does not send sample format {fmt.name} "
                f"(offers {', '.join(f.name for f in offered)})"
            )
        return fmt

    def _set(self, command: str, value: object) -> str:
        try:
            return self.link.command(f"{command} {value}")
        except DaqCommandError as exc:
            raise DaqConfigError(f"{self._device_name()} cannot do {command} {value}: {exc.reason}") from exc

    def _do_configure(self, config: DaqConfig) -> DaqConfig:
        fmt = self._choose_format()
        self._set("FORMAT", fmt.name)
        rate = float(self._set("RATE", f"{config.rate_hz:.17g}"))
        range_v = float(self._set("RANGE", f"{config.range_v:.17g}"))
        channel = int(self._set("CHAN", config.channel))
        self._format = fmt
        return DaqConfig(rate_hz=rate, range_v=range_v, channel=channel)

    def _do_start(self) -> None:
        self.link.command("START")

    def _do_read(self, timeout_s: float) -> RawBlock | None:
        frame = self.link.read_data_frame(timeout_s)
        if frame is None:
            return None
        cfg = self._config
        if cfg is not None and (frame.channel != cfg.channel or frame.sample_format is not self._format):
            raise DaqProtocolError(
                f"{self._label()}: frame of channel {frame.channel} / {frame.sample_format.name}, "
                f"configured channel {cfg.channel} / {self._format.name if self._format else '?'}"
            )
        return RawBlock(frame.first_index, frame.volts(), time.time())

    def _do_stop(self) -> int | None:
        return int(self.link.command("STOP"))
