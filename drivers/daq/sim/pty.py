"""Simulated serial devices on a pseudo-terminal, so pyserial and the real driver run unmodified.

:class:`PtyDevice` opens a pty (``os.openpty``) and serves a device model on the master side
from one thread (``select`` on the master, a wake pipe, and the model's next due time — no
busy loop). The host opens :attr:`PtyDevice.port`: the slave path, or, if ``link_path`` is
given, a symlink to it that the device moves on every replug — like udev's
``/dev/serial/by-id/...`` links — so a reconnecting driver finds the new pty at the same path.

- :class:`SimulatedSerialDaq`: the angvel DAQ (a :class:`~angvel.drivers.daq.sim.core.SimDaqCore`).
- :class:`ForeignSerialDevice`: a device of some other protocol that answers every line
  with fixed bytes (for the "garbage answer to identify" case).
- :class:`SimSerialDaqDriver`: registry name ``"sim-serial"``, the serial driver bundled with
  its own simulated device, which streams a simulated flow or, made with
  :meth:`SimSerialDaqDriver.on_signal`, samples a detector's light
  (:class:`~angvel.drivers.daq.sim.core.DetectorSignal`).
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import threading
import time
import tty
from pathlib import Path
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from angvel.drivers.daq.errors import DaqConfigError, DaqError, DaqStateError
from angvel.drivers.daq.link import ByteChannel
from angvel.drivers.daq.serial_driver import DEFAULT_BAUD, SerialDaqDriver
from angvel.drivers.daq.sim.core import SIM_MODELS, DetectorSignal, FaultPlan, OutItem, SimDaqCore, SimFault, SimSession, sim_model_for_rate
from angvel.drivers.daq.sim.replay import ReplayStream
from angvel.instrument.checks import nonnegative_float
from angvel.instrument.errors import ParameterError, SceneError
from angvel.instrument.sim.flow import flow_from_table
from angvel.instrument.sim.scene import Scene, load_scene

log = logging.getLogger(__name__)

READ_CHUNK = 4096
#: How long unplug()/replug()/close() wait for the device thread (s).
THREAD_WAIT_S = 10.0


class DeviceModel(Protocol):
    """What :class:`PtyDevice` serves: the device's behaviour, without transport."""

    wants_disconnect: bool

    def receive(self, data: bytes, now: float) -> None:
        """Bytes from the host."""
        ...

    def poll(self, now: float) -> float | None:
        """Produce what is due; the monotonic time to call again, or None."""
        ...

    def take_output(self, now: float) -> OutItem | None:
        """Next item to send, or None."""
        ...

    def on_unplugged(self, partial: OutItem | None = None) -> None:
        """The transport went away (``partial``: an item only partly sent)."""
        ...

    def on_plugged(self) -> None:
        """The transport is back."""
        ...


class ForeignDevice:
    """A device that speaks another protocol: every line it receives is answered with ``reply``."""

    def __init__(self, reply: bytes = b"Hello from Arduino! type 'help'\r\n") -> None:
        self.reply = bytes(reply)
        self.wants_disconnect = False
        self._out: list[bytes] = []

    def receive(self, data: bytes, now: float) -> None:
        """Answer each LF-terminated line with :attr:`reply`."""
        self._out.extend(self.reply for _ in range(data.count(b"\n")))

    def poll(self, now: float) -> float | None:
        """Nothing is ever due."""
        return None

    def take_output(self, now: float) -> OutItem | None:
        """The next pending answer."""
        return OutItem(self._out.pop(0)) if self._out else None

    def on_unplugged(self, partial: OutItem | None = None) -> None:
        """Forget pending answers."""
        self._out.clear()

    def on_plugged(self) -> None:
        """Nothing to do."""


class PtyDevice:
    """Serves ``model`` on a pseudo-terminal from a thread; a context manager.

    link_path: optional stable path (a symlink the device points at its current pty);
    replug_after_s: after the model asks to unplug, come back this long later (None: only
    on :meth:`replug`). Raises OSError if no pty can be made.
    """

    def __init__(
        self, model: DeviceModel, link_path: str | Path | None = None, replug_after_s: float | None = None
    ) -> None:
        self.model = model
        self.link_path = Path(link_path) if link_path is not None else None
        self.replug_after_s = (
            None if replug_after_s is None else nonnegative_float("replug_after_s", replug_after_s)
        )
        self._master: int | None = None
        self._slave: int | None = None
        self._slave_name = ""
        self._wake_r, self._wake_w = os.pipe()
        self._requests: list[str] = []
        self._lock = threading.Lock()
        self._done = threading.Condition(self._lock)
        self._generation = 0  # plug/unplug events handled
        self._closing = False
        self._replug_at: float | None = None
        self._out = bytearray()
        self._inflight: OutItem | None = None
        self.error: BaseException | None = None
        self.bytes_sent = 0
        self._plug()
        self._thread = threading.Thread(target=self._run, name=f"pty-device {self._slave_name}", daemon=True)
        self._thread.start()

    # -- public ----------------------------------------------------------------------------

    @property
    def port(self) -> str:
        """Path the host should open (the symlink if given, else the current slave)."""
        return str(self.link_path) if self.link_path is not None else self._slave_name

    @property
    def connected(self) -> bool:
        """True while the pty exists (the device is plugged in)."""
        return self._master is not None

    def unplug(self) -> None:
        """Close the pty now, as if the cable were pulled; waits until done."""
        self._request("unplug")

    def replug(self) -> None:
        """Open a new pty (and move the link to it); waits until done."""
        self._request("replug")

    def close(self) -> None:
        """Stop the thread and close the pty; idempotent. Re-raises an error from the thread."""
        if not self._thread.is_alive() and self._wake_w < 0:
            return
        self._closing = True
        self._wake()
        self._thread.join(THREAD_WAIT_S)
        if self._thread.is_alive():
            raise DaqError(f"pty device {self._slave_name}: thread did not stop within {THREAD_WAIT_S} s")
        for fd in (self._wake_r, self._wake_w):
            if fd >= 0:
                os.close(fd)
        self._wake_r = self._wake_w = -1
        if self.error is not None:
            err, self.error = self.error, None
            raise DaqError(f"pty device thread failed: {err!r}") from err

    def __enter__(self) -> PtyDevice:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- thread side -----------------------------------------------------------------------

    def _wake(self) -> None:
        with contextlib.suppress(OSError):
            os.write(self._wake_w, b"x")

    def _request(self, what: str) -> None:
        with self._lock:
            if not self._thread.is_alive():
                raise DaqStateError(f"pty device {self._slave_name} is closed")
            target = self._generation + 1
            self._requests.append(what)
            self._wake()
            if not self._done.wait_for(lambda: self._generation >= target, THREAD_WAIT_S):
                raise DaqError(f"pty device: {what} not done within {THREAD_WAIT_S} s")

    def _plug(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self._slave_name = os.ttyname(slave)
        if self.link_path is not None:
            tmp = self.link_path.with_name(self.link_path.name + ".new")
            if tmp.is_symlink() or tmp.exists():
                tmp.unlink()
            os.symlink(self._slave_name, tmp)
            os.replace(tmp, self.link_path)
        self.model.on_plugged()
        log.info("pty device plugged in at %s", self.port)

    def _unplug(self) -> None:
        partial = self._inflight if self._out else None
        self.model.on_unplugged(partial)
        self._out.clear()
        self._inflight = None
        fds = (self._master, self._slave)
        self._master = self._slave = None  # not connected from here on
        if self.link_path is not None and self.link_path.is_symlink():
            self.link_path.unlink()
        for fd in fds:
            if fd is not None:
                os.close(fd)
        log.info("pty device %s unplugged", self._slave_name)

    def _handled(self) -> None:
        with self._lock:
            self._generation += 1
            self._done.notify_all()

    def _run(self) -> None:
        try:
            while not self._closing:
                with self._lock:
                    requests, self._requests = self._requests, []
                for what in requests:
                    if what == "unplug" and self._master is not None:
                        self._unplug()
                    elif what == "replug" and self._master is None:
                        self._replug_at = None
                        self._plug()
                    self._handled()
                now = time.monotonic()
                if self._master is None:
                    if self._replug_at is not None and now >= self._replug_at:
                        self._replug_at = None
                        self._plug()
                        continue
                    wait = None if self._replug_at is None else self._replug_at - now
                    readable, _, _ = select.select([self._wake_r], [], [], wait)
                    if readable:
                        os.read(self._wake_r, 4096)
                    continue
                self._step(now)
        except BaseException as exc:  # surfaced by close()
            self.error = exc
            log.exception("pty device thread failed")
        finally:
            if self._master is not None:
                try:
                    self._unplug()
                except Exception:  # closing anyway
                    log.exception("pty device: unplug at exit failed")
            with self._lock:
                self._generation += 1 + len(self._requests)
                self._requests.clear()
                self._done.notify_all()

    def _step(self, now: float) -> None:
        master = self._master
        assert master is not None
        model = self.model
        wake = model.poll(now)
        if not self._out:
            item = model.take_output(now)
            if item is not None:
                self._out += item.data
                self._inflight = item
            elif model.wants_disconnect:
                self._unplug()
                if self.replug_after_s is not None:
                    self._replug_at = time.monotonic() + self.replug_after_s
                return
            else:
                self._inflight = None
        # wait for room to write (if there is something to send), a command, or the next due time
        timeout = None if wake is None else max(0.0, wake - time.monotonic())
        readable, writable, _ = select.select(
            [master, self._wake_r], [master] if self._out else [], [], timeout
        )
        if self._wake_r in readable:
            os.read(self._wake_r, 4096)
        if master in readable:
            try:
                data = os.read(master, READ_CHUNK)
            except (BlockingIOError, InterruptedError):
                data = b""
            if data:
                model.receive(data, time.monotonic())
        if master in writable and self._out:
            try:
                n = os.write(master, self._out)
            except (BlockingIOError, InterruptedError):
                n = 0
            del self._out[:n]
            self.bytes_sent += n
            if not self._out:
                self._inflight = None


class SimulatedSerialDaq(PtyDevice):
    """The angvel simulated DAQ on a pty, backed by a FlowStream, a detector ``signal`` or a
    stream written beforehand (see :class:`SimDaqCore` for the arguments; ``link_path`` as for
    :class:`PtyDevice`). daq_model: ``SIM-DAQ-1`` (≤ 250 kS/s) or ``SIM-DAQ-2`` (≤ 2 MS/s;
    :data:`~angvel.drivers.daq.sim.core.SIM_MODELS`); replay, replay_fs_hz: a 1-D ``.npy`` of
    volts and its rate (Hz; default the scene's fs) to send instead of simulating a flow
    (:class:`~angvel.drivers.daq.sim.replay.ReplayStream`). The unplug/replug of a fault plan's
    ``disconnect_after`` / ``reconnect_after_s`` is carried out here. Raises ParameterError
    for an unknown daq_model or a bad replay."""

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
        link_path: str | Path | None = None,
        idn_reply: str | None = None,
        signal: DetectorSignal | None = None,
        prepare_timeout_s: float = 1.0,
        daq_model: str = "SIM-DAQ-1",
        replay: str | Path | None = None,
        replay_fs_hz: float | None = None,
    ) -> None:
        if daq_model not in SIM_MODELS:
            raise ParameterError(f"daq_model must be one of {', '.join(SIM_MODELS)}, got {daq_model!r}")
        capabilities, identity = SIM_MODELS[daq_model]
        stream = None
        if replay is not None:
            fs = replay_fs_hz if replay_fs_hz is not None else (scene.fs if scene is not None else None)
            if fs is None:
                raise ParameterError("a replayed stream needs its rate: give replay_fs_hz (or a scene)")
            stream = ReplayStream(replay, fs)
        core = SimDaqCore(
            scene,
            rng,
            paced=paced,
            frame_samples=frame_samples,
            faults=faults,
            fault_rng=fault_rng,
            fifo_frames=fifo_frames,
            n_transits=n_transits,
            idn_reply=idn_reply,
            signal=signal,
            prepare_timeout_s=prepare_timeout_s,
            capabilities=capabilities,
            identity=identity,
            replay=stream,
        )
        self.core = core
        super().__init__(core, link_path=link_path, replug_after_s=core.faults.reconnect_after_s)

    @property
    def sessions(self) -> list[SimSession]:
        """Streaming sessions so far."""
        return self.core.sessions

    @property
    def fault_log(self) -> list[SimFault]:
        """Faults injected so far."""
        return self.core.fault_log

    def destroyed(self, session: int = 0) -> list[tuple[int, int]]:
        """Device-counter ranges of ``session`` that faults destroyed."""
        return self.core.destroyed(session)


class SimSerialDaqDriver(SerialDaqDriver):
    """The serial driver together with its own simulated device (registry name ``"sim-serial"``).

    scene: scene name or file ("paper"); seed: seeds the flow's numpy Generator; paced:
    real-time vs free-running; frame_samples: samples per frame; faults / fault_seed: fault
    plan and the seed of its generator; noise: keep the scene's detector noise; flow: a
    ``[flow]``-shaped table (``kind``, ``omega``, ``axis_D``, …) that replaces the scene's flow
    (:meth:`~angvel.instrument.sim.scene.Scene.with_flow`; checked at open); daq_model:
    ``SIM-DAQ-1`` (≤ 250 kS/s), ``SIM-DAQ-2`` (≤ 2 MS/s) or ``auto`` (the default: the first
    whose rates reach the scene's fs); replay: a 1-D ``.npy`` of volts sampled at the scene's
    fs, sent instead of the simulated flow. The device
    starts at :meth:`open` and stops at :meth:`close`; it is :attr:`device`. Made with
    :meth:`on_signal` the device samples a detector's light instead of the scene's flow.
    """

    name = "sim-serial"
    #: Options that describe the simulated flow: meaningless for a device sampling a signal.
    FLOW_OPTIONS = ("scene", "seed", "noise", "flow")

    def __init__(
        self,
        scene: str = "paper",
        seed: int = 0,
        paced: bool = True,
        frame_samples: int = 256,
        faults: FaultPlan | None = None,
        fault_seed: int = 0,
        noise: bool = True,
        sample_format: str = "auto",
        command_timeout_s: float = 2.0,
        flow: Mapping[str, Any] | None = None,
        daq_model: str = "auto",
        replay: str | None = None,
    ) -> None:
        super().__init__("", DEFAULT_BAUD, sample_format=sample_format, command_timeout_s=command_timeout_s)
        if daq_model != "auto" and daq_model not in SIM_MODELS:
            raise DaqConfigError(f"sim-serial: option 'daq_model' must be auto or one of {', '.join(SIM_MODELS)}, "
                                 f"got {daq_model!r}")
        self._daq_model = daq_model
        self._replay = replay
        self._scene_name = scene
        self._flow = None if flow is None else dict(flow)
        if self._flow is not None:
            try:
                flow_from_table(self._flow)
            except SceneError as exc:
                raise DaqConfigError(f"sim-serial: option 'flow': {exc}") from exc
        self._seed = int(seed)
        self._paced = bool(paced)
        self._frame_samples = frame_samples
        self._faults = faults
        self._fault_seed = int(fault_seed)
        self._noise = bool(noise)
        self._signal: DetectorSignal | None = None
        self.device: SimulatedSerialDaq | None = None

    @classmethod
    def on_signal(cls, signal: DetectorSignal, **options: Any) -> SimSerialDaqDriver:
        """A driver whose simulated device samples ``signal`` (a
        :class:`~angvel.drivers.daq.sim.core.DetectorSignal`, on the host's monotonic clock) instead
        of a scene's flow, in real time; ``options`` as for the constructor, except the flow's
        (:data:`FLOW_OPTIONS`). At each START the device waits up to half the command timeout
        for the light to be ready. Raises DaqConfigError naming an option it refuses."""
        for key in cls.FLOW_OPTIONS:
            if key in options:
                raise DaqConfigError(f"sim-serial: option {key!r} describes a simulated flow; this device "
                                     "samples the simulated detector's light")
        if options.get("paced", True) is not True:
            raise DaqConfigError("sim-serial: option 'paced' must be true: the light is made in real time")
        driver = cls(**options)
        driver._signal = signal
        return driver

    @classmethod
    def table_option(cls, key: str, table: Mapping[str, Any], name: str) -> Any:
        """``faults`` may be given as a table (see :meth:`FaultPlan.from_table`); ``flow`` is a
        table (a scene's ``[flow]`` keys)."""
        if key == "faults":
            return FaultPlan.from_table(table, name)
        if key == "flow":
            return dict(table)
        return super().table_option(key, table, name)

    def _describe_port(self) -> str:
        return self.url or "sim"

    def _open_channel(self) -> ByteChannel:
        if self.device is None:
            scene = None
            if self._signal is None:
                scene = load_scene(self._scene_name)
                if self._flow is not None:
                    try:
                        scene = scene.with_flow(self._flow)
                    except SceneError as exc:
                        raise DaqConfigError(f"sim-serial: option 'flow': {exc}") from exc
                if not self._noise:
                    scene = scene.with_detector(noise_std=0.0)
            model = self._daq_model
            if model == "auto":  # the slowest device that samples the scene at its rate
                model = sim_model_for_rate(scene.fs if scene is not None else 0.0)
            try:
                self.device = SimulatedSerialDaq(
                    scene,
                    np.random.default_rng(self._seed),
                    paced=self._paced,
                    frame_samples=self._frame_samples,
                    faults=self._faults,
                    fault_rng=np.random.default_rng(self._fault_seed),
                    signal=self._signal,
                    prepare_timeout_s=0.5 * self.command_timeout_s,
                    daq_model=model,
                    replay=self._replay,
                )
            except ParameterError as exc:
                raise DaqConfigError(f"sim-serial: {exc}") from exc
            self.url = self.device.port
        return super()._open_channel()

    def close(self) -> None:
        """Close the driver, then stop the simulated device."""
        try:
            super().close()
        finally:
            device, self.device = self.device, None
            if device is not None:
                device.close()
