"""The simulated DAQ's firmware: the device side of docs/daq-protocol.md, with fault injection.

:class:`SimDaqCore` is transport-free. A transport (the pty device in
:mod:`angvel.drivers.daq.sim.pty`, the pyusb backend in :mod:`angvel.drivers.daq.sim.usb`) hands it the
host's bytes (:meth:`receive`), lets it produce frames when they are due (:meth:`poll`) and
takes bytes to send (:meth:`take_output`).

Samples come from a :class:`~angvel.instrument.sim.stream.FlowStream` on the given scene, created
at the first START at the configured rate from the given generator — so
``FlowStream(scene.with_fs(rate), np.random.default_rng(seed))`` reproduces, sample for
sample, what the device sends. The flow advances only while the device streams. Or, given a
``signal`` (a :class:`DetectorSignal`: the simulated photodetector of a rig of simulated
devices, :mod:`angvel.drivers.bench.coupled`), they are that detector's output at each
sample's time on the host's monotonic clock (paced only: the light is made in real time). Or,
given a ``replay`` (:class:`~angvel.drivers.daq.sim.replay.ReplayStream`), they are a stream
written beforehand, so that making it costs no CPU while the device streams (START at another
rate than the replay's is refused).

Two device models: ``SIM-DAQ-1`` (:data:`SIM_CAPABILITIES`, like the paper's NI USB-6215, ≤
250 kS/s) and ``SIM-DAQ-2`` (:data:`SIM_FAST_CAPABILITIES`, ≤ 2 MS/s on one channel, like NI's
X-series USB-6361), chosen by name from :data:`SIM_MODELS`.

Paced mode produces a frame when its last sample's time has come (real time); a device FIFO
of ``fifo_frames`` frames that fills up (host not reading, stalls) overflows and the frames
are lost, as in real firmware. Free-running mode produces frames as fast as the transport
takes them (never overflows).

Faults (:class:`FaultPlan`) name data frames by their number ``k`` — the k-th frame the device
produced since it was created, counting from 0 over all sessions. Every fault is logged as a
:class:`SimFault` with the exact device-counter range it destroyed.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from angvel.drivers.daq.base import DaqConstraints
from angvel.drivers.daq.protocol import (
    MAX_COMMAND,
    Capabilities,
    SampleFormat,
    command_word,
    encode_data_frame,
    encode_reply_frame,
    format_capabilities,
    format_identity,
    volts_to_codes,
)
from angvel.drivers.daq.sim.replay import ReplayStream
from angvel.instrument.checks import integer, nonnegative_float, positive_float
from angvel.instrument.errors import ParameterError
from angvel.instrument.sim.scene import Scene
from angvel.instrument.sim.stream import FlowStream

log = logging.getLogger(__name__)

#: What the simulated device offers (modelled on the NI USB-6215: ≤ 250 kS/s, four ranges).
SIM_CAPABILITIES = Capabilities(
    constraints=DaqConstraints(
        min_rate_hz=100.0, max_rate_hz=250_000.0, ranges_v=(10.0, 5.0, 1.0, 0.2), channels=tuple(range(8))
    ),
    formats=(SampleFormat.I16, SampleFormat.F32),
    max_count=4096,
)
SIM_IDENTITY = ("angvel", "SIM-DAQ-1", "SIM0001", "1.0")
#: The fast simulated device: ≤ 2 MS/s on one channel (NI X-series USB-6361: 2 MS/s single
#: channel, 1 MS/s aggregate; ±10/5/2/1/0.5/0.2/0.1 V), for flows sampled at 1 MS/s.
SIM_FAST_CAPABILITIES = Capabilities(
    constraints=DaqConstraints(
        min_rate_hz=100.0, max_rate_hz=2_000_000.0, ranges_v=(10.0, 5.0, 2.0, 1.0, 0.5, 0.2, 0.1),
        channels=tuple(range(16)),
    ),
    formats=(SampleFormat.I16, SampleFormat.F32),
    max_count=4096,
)
SIM_FAST_IDENTITY = ("angvel", "SIM-DAQ-2", "SIM0002", "1.0")
#: The simulated device models by name: (capabilities, identity).
SIM_MODELS = {"SIM-DAQ-1": (SIM_CAPABILITIES, SIM_IDENTITY), "SIM-DAQ-2": (SIM_FAST_CAPABILITIES, SIM_FAST_IDENTITY)}


def sim_model_for_rate(fs_hz: float) -> str:
    """The slowest simulated device model that samples at ``fs_hz`` (Hz): ``SIM-DAQ-1`` up to
    250 kS/s, else ``SIM-DAQ-2`` (which refuses a rate above its 2 MS/s when started)."""
    return next((name for name, (caps, _) in SIM_MODELS.items() if caps.constraints.max_rate_hz >= fs_hz),
                "SIM-DAQ-2")


#: Power-up settings (restored on every (re)plug, like a rebooted microcontroller).
POWER_UP = {"rate_hz": 100_000.0, "range_v": 10.0, "channel": 0, "format": SampleFormat.I16}
#: Faults that destroy samples.
DESTRUCTIVE = frozenset({"corrupt", "drop", "overflow", "disconnect"})
COMMAND_LOG = 1000


@dataclass(frozen=True)
class FaultPlan:
    """Faults to inject, by data frame number (see the module docstring).

    corrupt: frames sent with one byte changed (position and value from ``fault_rng``);
    drop: frames never sent; garbage_before: frame → number of random bytes sent just before
    it; stall_before: frame → seconds the transmitter pauses from the moment the device
    produces that frame (acquisition goes on: frames queue in the FIFO and, in paced mode,
    overflow once it is full; in free-running mode nothing is lost); disconnect_after: the device unplugs
    once this frame is sent; reconnect_after_s: it comes back (new pty / re-enumerated) this
    long after unplugging (None: only when told to).
    """

    corrupt: frozenset[int] = frozenset()
    drop: frozenset[int] = frozenset()
    garbage_before: Mapping[int, int] = field(default_factory=dict)
    stall_before: Mapping[int, float] = field(default_factory=dict)
    disconnect_after: int | None = None
    reconnect_after_s: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "corrupt", frozenset(integer("corrupt frame", k) for k in self.corrupt))
        object.__setattr__(self, "drop", frozenset(integer("drop frame", k) for k in self.drop))
        both = self.corrupt & self.drop
        if both:
            raise ParameterError(f"frames {sorted(both)} are both corrupted and dropped")
        for k, n in self.garbage_before.items():
            if integer("garbage frame", k) < 0 or integer("garbage bytes", n) < 1:
                raise ParameterError(f"garbage_before needs frame >= 0 and bytes >= 1, got {k}: {n}")
        for k, s in self.stall_before.items():
            integer("stall frame", k)
            positive_float("stall seconds", s)
        if any(k < 0 for k in self.corrupt | self.drop):
            raise ParameterError("frame numbers must be >= 0")
        if self.disconnect_after is not None and integer("disconnect_after", self.disconnect_after) < 0:
            raise ParameterError(f"disconnect_after must be >= 0, got {self.disconnect_after}")
        if self.reconnect_after_s is not None:
            nonnegative_float("reconnect_after_s", self.reconnect_after_s)

    @property
    def needs_rng(self) -> bool:
        """True if the plan draws random bytes or positions (corruption, garbage)."""
        return bool(self.corrupt or self.garbage_before)

    @classmethod
    def from_table(cls, table: Mapping[str, object], name: str = "faults") -> FaultPlan:
        """The plan written as a TOML table (keys as the fields; frame-number keys of
        ``garbage_before``/``stall_before`` as strings). ``name`` prefixes the keys in error
        messages (e.g. ``daq.options.faults``). Raises ParameterError naming the bad key."""
        if not isinstance(table, Mapping):
            raise ParameterError(f"{name} must be a table, got {table!r}")
        fields = ("corrupt", "drop", "garbage_before", "stall_before", "disconnect_after", "reconnect_after_s")
        unknown = sorted(set(table) - set(fields))
        if unknown:
            raise ParameterError(f"unknown key {name + '.' + unknown[0]!r}; known keys here: {', '.join(fields)}")

        def is_int(v: object) -> bool:
            return isinstance(v, int) and not isinstance(v, bool)

        def frames(k: str) -> frozenset[int]:
            v = table.get(k, [])
            if not isinstance(v, list) or not all(is_int(x) and x >= 0 for x in v):
                raise ParameterError(f"{name}.{k}: must be a list of frame numbers >= 0, got {v!r}")
            return frozenset(v)

        def by_frame(k: str, kind: type) -> dict[int, int | float]:
            sub = table.get(k, {})
            if not isinstance(sub, Mapping):
                raise ParameterError(f"{name}.{k}: must be a table of frame number = value, got {sub!r}")
            out: dict[int, int | float] = {}
            for fk, fv in sub.items():
                try:
                    frame = int(fk)
                except ValueError:
                    raise ParameterError(f"{name}.{k}.{fk}: keys must be frame numbers") from None
                ok = is_int(fv) or (kind is float and isinstance(fv, float))
                if not ok:
                    what = "an integer" if kind is int else "a number"
                    raise ParameterError(f"{name}.{k}.{fk}: must be {what}, got {fv!r}")
                out[frame] = kind(fv)
            return out

        disconnect = table.get("disconnect_after")
        if disconnect is not None and not is_int(disconnect):
            raise ParameterError(f"{name}.disconnect_after: must be an integer, got {disconnect!r}")
        reconnect = table.get("reconnect_after_s")
        if reconnect is not None and not (is_int(reconnect) or isinstance(reconnect, float)):
            raise ParameterError(f"{name}.reconnect_after_s: must be a number, got {reconnect!r}")
        fields_given = dict(
            corrupt=frames("corrupt"),
            drop=frames("drop"),
            garbage_before=by_frame("garbage_before", int),
            stall_before=by_frame("stall_before", float),
            disconnect_after=disconnect,
            reconnect_after_s=None if reconnect is None else float(reconnect),  # type: ignore[arg-type]
        )
        try:
            return cls(**fields_given)  # type: ignore[arg-type]
        except ParameterError as exc:
            raise ParameterError(f"{name}: {exc}") from exc


@dataclass(frozen=True)
class SimFault:
    """One injected fault: its kind, frame number (None for an unplug; for a run of overflowed
    frames, which share one record, the first), the session it hit, and the device-counter
    range [start, stop) of that session it destroyed (empty for garbage and stalls), with the
    flow index of ``start``."""

    kind: str
    frame: int | None
    session: int
    start: int
    stop: int
    world_start: int

    @property
    def destroys(self) -> bool:
        """True if the fault lost samples."""
        return self.kind in DESTRUCTIVE and self.stop > self.start


class DetectorSignal(Protocol):
    """What a simulated DAQ samples instead of a flow: a detector's output at given times of
    the host's monotonic clock (``time.monotonic()``, s)."""

    def prepare(self, timeout_s: float) -> bool:
        """Make the light ready for an acquisition starting now (e.g. finish computing the beam
        of a hologram just shown), waiting at most ``timeout_s`` s; False if it is not. Never
        raises."""

    def detector_volts(self, t: np.ndarray, fs_hz: float) -> np.ndarray:
        """The detector output at times ``t`` (s, increasing, not in the future) sampled at
        ``fs_hz``, V."""


@dataclass(frozen=True)
class SimSession:
    """One START..STOP (or unplug) of the device: ``world_start`` is the flow index of its
    counter 0; ``flow`` indexes :attr:`SimDaqCore.flows` (-1: the session sampled a
    :class:`DetectorSignal`, not a flow)."""

    number: int
    world_start: int
    rate_hz: float
    flow: int


@dataclass
class OutItem:
    """One thing for the transport to send: a frame's (or garbage's) bytes; for a data frame
    its number and session counter range; whether an unplug follows it."""

    data: bytes
    frame: int | None = None  # data frame number, None for replies and garbage
    start: int = 0  # session counter range of a data frame
    stop: int = 0
    disconnect_after: bool = False


class SimDaqCore:
    """Device side of the protocol, backed by a FlowStream, with fault injection.

    scene: what to simulate; rng: seeded generator the flow is drawn from (used as given for
    the first flow); paced: real-time pacing vs free-running; frame_samples: samples per DATA
    frame; faults / fault_rng: what to break and the generator for where; fifo_frames: device
    FIFO depth; n_transits, flow_rate_hz: passed to FlowStream; identity: (vendor, model,
    serial, firmware); idn_reply: replace the whole IDN reply text (to simulate a wrong device);
    signal: sample this :class:`DetectorSignal` instead of a flow of ``scene`` (which may then be
    None; needs ``paced``), waiting at each START at most ``prepare_timeout_s`` s for it to be
    ready (:meth:`DetectorSignal.prepare`); replay: send this
    :class:`~angvel.drivers.daq.sim.replay.ReplayStream` instead (``scene`` may be None).
    Raises ParameterError for bad values.
    """

    def __init__(
        self,
        scene: Scene | None,
        rng: np.random.Generator,
        *,
        paced: bool = True,
        frame_samples: int = 256,
        faults: FaultPlan | None = None,
        fault_rng: np.random.Generator | None = None,
        fifo_frames: int = 64,
        n_transits: int | None = None,
        flow_rate_hz: float | None = None,
        capabilities: Capabilities = SIM_CAPABILITIES,
        identity: tuple[str, str, str, str] = SIM_IDENTITY,
        idn_reply: str | None = None,
        signal: DetectorSignal | None = None,
        prepare_timeout_s: float = 1.0,
        replay: ReplayStream | None = None,
    ) -> None:
        if signal is None and scene is None and replay is None:
            raise ParameterError("a simulated DAQ needs a scene (its flow), a signal to sample or a stream to replay")
        if signal is not None and replay is not None:
            raise ParameterError("a simulated DAQ samples a signal or replays a stream, not both")
        if signal is not None and not paced:
            raise ParameterError("a simulated DAQ sampling a signal must be paced: the light is made in real time")
        if not isinstance(rng, np.random.Generator):
            raise ParameterError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self.faults = faults or FaultPlan()
        if self.faults.needs_rng and not isinstance(fault_rng, np.random.Generator):
            raise ParameterError(
                "a fault plan with corruption or garbage needs fault_rng (a numpy Generator)"
            )
        n = integer("frame_samples", frame_samples)
        if not 1 <= n <= capabilities.max_count:
            raise ParameterError(f"frame_samples must be 1..{capabilities.max_count}, got {frame_samples}")
        depth = integer("fifo_frames", fifo_frames)
        if depth < 1:
            raise ParameterError(f"fifo_frames must be >= 1, got {fifo_frames}")
        self.scene = scene
        self.signal = signal
        self.replay = replay
        self.prepare_timeout_s = nonnegative_float("prepare_timeout_s", prepare_timeout_s)
        self.paced = bool(paced)
        self.frame_samples = n
        self.fifo_frames = depth
        self.capabilities = capabilities
        self._rng = rng
        self._fault_rng = fault_rng
        self._n_transits = n_transits
        self._flow_rate_hz = flow_rate_hz
        self._idn = f"OK IDN {format_identity(*identity)}" if idn_reply is None else idn_reply
        self._lock = threading.Lock()
        self.flows: list[FlowStream] = []
        self._sessions: list[SimSession] = []
        self._faults: list[SimFault] = []
        self._commands: deque[str] = deque(maxlen=COMMAND_LOG)
        self._fifo: deque[OutItem] = deque()
        self._fifo_data = 0
        self._line = bytearray()
        self._line_overflow = False
        self._frame_no = 0
        self._stall_until = 0.0
        self.wants_disconnect = False
        self._power_up()

    # -- records (safe to read from another thread) -------------------------------------

    @property
    def sessions(self) -> list[SimSession]:
        """Sessions so far (copy)."""
        with self._lock:
            return list(self._sessions)

    @property
    def fault_log(self) -> list[SimFault]:
        """Faults injected so far (copy)."""
        with self._lock:
            return list(self._faults)

    @property
    def commands(self) -> list[str]:
        """The last :data:`COMMAND_LOG` command lines received, as text (copy)."""
        with self._lock:
            return list(self._commands)

    @property
    def frames_produced(self) -> int:
        """Data frames produced so far (including dropped and overflowed ones)."""
        return self._frame_no

    def destroyed(self, session: int = 0) -> list[tuple[int, int]]:
        """Device-counter ranges [start, stop) of ``session`` destroyed by faults, merged, sorted."""
        spans = sorted((f.start, f.stop) for f in self.fault_log if f.session == session and f.destroys)
        merged: list[tuple[int, int]] = []
        for a, b in spans:
            if merged and a <= merged[-1][1]:
                merged[-1] = (merged[-1][0], max(b, merged[-1][1]))
            else:
                merged.append((a, b))
        return merged

    # -- state -----------------------------------------------------------------------------

    def _power_up(self) -> None:
        self.rate_hz = POWER_UP["rate_hz"]
        self.range_v = POWER_UP["range_v"]
        self.channel = POWER_UP["channel"]
        self.sample_format: SampleFormat = POWER_UP["format"]
        self.streaming = False
        self.counter = 0  # device sample counter of the current / last session
        self._t0 = 0.0

    def _record(self, kind: str, frame: int | None, start: int, stop: int) -> None:
        session = len(self._sessions) - 1
        world = self._sessions[-1].world_start + start if self._sessions else 0
        with self._lock:
            last = self._faults[-1] if self._faults else None
            if (
                kind == "overflow"
                and last
                and last.kind == kind
                and last.session == session
                and last.stop == start
            ):
                # one record per run of overflowed frames keeps the log bounded by the events
                self._faults[-1] = SimFault(kind, last.frame, session, last.start, stop, last.world_start)
            else:
                self._faults.append(SimFault(kind, frame, session, start, stop, world))

    def _reply(self, text: str) -> None:
        self._fifo.append(OutItem(encode_reply_frame(text)))

    # -- host → device ---------------------------------------------------------------------

    def receive(self, data: bytes, now: float) -> None:
        """Bytes from the host: complete lines are executed as commands."""
        for byte in data:
            if byte == 0x0A:
                if self._line_overflow:
                    self._reply("ERR ? command line longer than 256 bytes")
                else:
                    self._execute(self._line.decode("ascii", errors="replace").rstrip("\r"), now)
                self._line.clear()
                self._line_overflow = False
            elif len(self._line) < MAX_COMMAND:
                self._line.append(byte)
            else:
                self._line_overflow = True

    def _execute(self, line: str, now: float) -> None:
        with self._lock:
            self._commands.append(line)
        word, _, arg = line.partition(" ")
        arg = arg.strip()
        caps = self.capabilities.constraints
        if word == "IDN?":
            self._reply(self._idn)
        elif word == "CAP?":
            self._reply(f"OK CAP {format_capabilities(self.capabilities)}")
        elif word == "STOP":
            if self.streaming:
                self.streaming = False
            self._reply(f"OK STOP {self.counter}")
        elif self.streaming and word in ("RATE", "RANGE", "CHAN", "FORMAT", "START"):
            self._reply(f"ERR {word} not allowed while streaming")
        elif word == "RATE":
            value = _number(arg)
            if value is None or not caps.min_rate_hz <= value <= caps.max_rate_hz:
                self._reply(f"ERR RATE {arg} Hz is outside {caps.min_rate_hz:g}..{caps.max_rate_hz:g} Hz")
            else:
                self.rate_hz = value
                self._reply(f"OK RATE {value!r}")
        elif word == "RANGE":
            value = _number(arg)
            match = [r for r in caps.ranges_v if value is not None and math.isclose(r, value, rel_tol=1e-9)]
            if not match:
                offered = ",".join(f"{r:g}" for r in caps.ranges_v)
                self._reply(f"ERR RANGE {arg} V is not one of {offered}")
            else:
                self.range_v = match[0]
                self._reply(f"OK RANGE {match[0]!r}")
        elif word == "CHAN":
            if not arg.isdigit() or int(arg) not in caps.channels:
                self._reply(f"ERR CHAN {arg} is not a channel of this device")
            else:
                self.channel = int(arg)
                self._reply(f"OK CHAN {self.channel}")
        elif word == "FORMAT":
            names = {f.name: f for f in self.capabilities.formats}
            if arg not in names:
                self._reply(f"ERR FORMAT {arg} is not one of {','.join(names)}")
            else:
                self.sample_format = names[arg]
                self._reply(f"OK FORMAT {arg}")
        elif word == "START":
            refused = self._start(now)
            self._reply(refused or "OK START")
        else:
            self._reply(f"ERR {command_word(line) or '?'} unknown command")

    def _start(self, now: float) -> str | None:
        """Start a session; None, or the ERR reply when it cannot start."""
        if self.replay is not None:
            if not math.isclose(self.rate_hz, self.replay.fs, rel_tol=1e-9):
                return (f"ERR START the replayed stream is sampled at {self.replay.fs:g} Hz, "
                        f"not at the RATE {self.rate_hz:g} Hz")
            self._begin(self.replay.position, -1)
            return None
        if self.signal is not None:
            if not self.signal.prepare(self.prepare_timeout_s):
                log.warning("simulated DAQ: the light was not ready within %g s of START; the first "
                            "samples see the beam as it was", self.prepare_timeout_s)
            self._begin(0, -1)  # acquisition starts once the light is ready
            return None
        assert self.scene is not None  # a scene or a signal (checked when made)
        if not self.flows or self.flows[-1].scene.fs != self.rate_hz:
            rng = self._rng if not self.flows else self._rng.spawn(1)[0]
            self.flows.append(
                FlowStream(self.scene.with_fs(self.rate_hz), rng, self._n_transits, self._flow_rate_hz)
            )
        flow = self.flows[-1]
        _ = flow.sim.field  # build the simulator's field now, not in the first frame's time
        self._begin(flow.position, len(self.flows) - 1)  # acquisition starts once the device is ready
        return None

    def _begin(self, world_start: int, flow_index: int) -> None:
        """Log a new session (its first sample at ``world_start`` of its source, flow
        ``flow_index`` or -1) and start streaming from device counter 0 now."""
        with self._lock:
            self._sessions.append(SimSession(len(self._sessions), world_start, self.rate_hz, flow_index))
        self.streaming = True
        self.counter = 0
        self._t0 = time.monotonic()

    # -- production ------------------------------------------------------------------------

    def poll(self, now: float) -> float | None:
        """Produce the frames that are due; return the monotonic time (s) to call again, or
        None if only host input or transport room can change anything."""
        wake: float | None = None
        if self.streaming:
            if self.paced:
                while True:
                    due = self._t0 + (self.counter + self.frame_samples) / self.rate_hz
                    if due > now:
                        break
                    self._produce(now)
                wake = due
            else:
                while self.streaming and self._fifo_data < self.fifo_frames:
                    self._produce(now)
        if self._stall_until > now:
            wake = self._stall_until if wake is None else min(wake, self._stall_until)
        return wake

    def _produce(self, now: float) -> None:
        k = self._frame_no
        self._frame_no += 1
        n = self.frame_samples
        start = self.counter
        if self.signal is not None:  # the samples' times: they are all due (paced)
            volts = self.signal.detector_volts(self._t0 + (start + np.arange(n)) / self.rate_hz, self.rate_hz)
        elif self.replay is not None:
            volts = self.replay.read(n)
        else:
            volts = self.flows[-1].read(n)
        self.counter += n
        plan = self.faults
        if k in plan.stall_before:
            self._stall_until = max(self._stall_until, now + float(plan.stall_before[k]))
            self._record("stall", k, start, start)
        if k in plan.drop:
            self._record("drop", k, start, start + n)
            return
        if self._fifo_data >= self.fifo_frames:
            self._record("overflow", k, start, start + n)
            return
        if self.sample_format is SampleFormat.I16:
            codes, scale = volts_to_codes(volts, self.range_v)
            data = encode_data_frame(start, codes, SampleFormat.I16, self.channel, scale)
        else:
            data = encode_data_frame(start, volts, SampleFormat.F32, self.channel)
        if k in plan.corrupt:
            assert self._fault_rng is not None
            buf = bytearray(data)
            pos = int(self._fault_rng.integers(0, len(buf)))
            buf[pos] ^= int(self._fault_rng.integers(1, 256))
            data = bytes(buf)
            self._record("corrupt", k, start, start + n)
        if k in plan.garbage_before:
            assert self._fault_rng is not None
            junk = self._fault_rng.integers(0, 256, plan.garbage_before[k], dtype=np.uint8).tobytes()
            self._fifo.append(OutItem(junk))
            self._record("garbage", k, start, start)
        self._fifo.append(
            OutItem(
                data,
                frame=k,
                start=start,
                stop=start + n,
                disconnect_after=plan.disconnect_after == k,
            )
        )
        self._fifo_data += 1

    def take_output(self, now: float) -> OutItem | None:
        """The next frame (or garbage) to transmit, None if none is ready or the transmitter is
        stalled. After the frame that triggers an unplug, :attr:`wants_disconnect` is True."""
        if self.wants_disconnect or now < self._stall_until or not self._fifo:
            return None
        item = self._fifo.popleft()
        if item.frame is not None:
            self._fifo_data -= 1
        if item.disconnect_after:
            self.wants_disconnect = True
        return item

    # -- plug events -------------------------------------------------------------------------

    def on_unplugged(self, partial: OutItem | None = None) -> None:
        """The transport went away: frames still in the FIFO (and ``partial``, a frame only
        partly sent) are destroyed; the device powers down."""
        lost = [
            it for it in ([partial] if partial is not None else []) + list(self._fifo) if it.frame is not None
        ]
        if self.streaming or lost:
            start = min((it.start for it in lost), default=self.counter)
            self._record("disconnect", None, start, self.counter)
        self._fifo.clear()
        self._fifo_data = 0
        self._line.clear()
        self._stall_until = 0.0
        self.wants_disconnect = False
        self._power_up()

    def on_plugged(self) -> None:
        """The transport is back: the device boots with its power-up settings."""
        self._power_up()


def _number(text: str) -> float | None:
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None
