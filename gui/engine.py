"""The acquisition engine's logic object, :class:`EngineWorker`, run in a process of its own
by :mod:`angvel.gui.engine_process` (the window talks to it through :class:`~angvel.gui.engine_process.EngineProcess`).

The worker owns the :class:`~angvel.instrument.acquire.session.LiveSession` and the DAQ. Everything
that may block — building the rig's driver, ``session.start()`` (opens the DAQ, spawns the fit
processes: a second or more), ``session.stop()``, ``session.status()`` (reads the HDF5 file's
size) — runs in the engine's event loop; commands arrive as messages (a Qudi-style logic
object; INSTRUMENT_ANCHORS lessons 8, 9). The GUI thread never waits on it.

While a run is on, a QTimer (``poll_hz``, default 30 Hz) drains the display's bus
subscription (bounded, keep-latest) and reads the display's own ring-buffer consumer,
decimates the new samples min/max into fixed bins (:mod:`angvel.gui.decimate`) and emits *one*
:class:`FrameBatch` per tick — never one signal per data chunk. A second timer (``status_hz``,
default 5 Hz) emits the status snapshot and the DAQ's :class:`DeviceInfo`. The fit processes
start when the engine does and serve every run (new ones after a run that failed). A run that ends by
itself (the DAQ failed and could not reconnect, or the worker failed) is stopped here and
reported through :attr:`EngineWorker.stopped` with its error.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from PySide6.QtCore import QObject, QTimer, Signal, Slot

from angvel.gui.decimate import TraceBins, TraceDecimator
from angvel.gui.devices import CONNECTED, DISCONNECTED, FAILED, DeviceInfo
from angvel.instrument.acquire.results import LiveResult, LostSamples
from angvel.drivers.compose import build_rig
from angvel.instrument.acquire.rig import RigConfig
from angvel.instrument.acquire.session import LiveSession, recording_settings_for
from angvel.instrument.acquire.state import FINAL_STATES, RunState
from angvel.instrument.acquire.worker import start_fit_pool, wait_fit_pool
from angvel.instrument.errors import AngvelError

log = logging.getLogger(__name__)

#: Errors a start, stop or probe may raise that are shown in the window, not propagated.
ENGINE_ERRORS: tuple[type[BaseException], ...] = (AngvelError, OSError, RuntimeError, ValueError)


@dataclass(frozen=True)
class RunSpec:
    """What to run: fitter ``preset``, Ω ``model`` (a name of MODEL_NAMES or an .onnx path),
    DAQ sample rate ``rate_hz`` (Hz), ``record_path`` (an HDF5 file to create, or None);
    display: ``trace_seconds`` of trace (s) over ``trace_columns`` pixel columns."""

    preset: str
    model: str
    rate_hz: float
    record_path: Path | None = None
    trace_seconds: float = 4.0
    trace_columns: int = 1000
    stop_timeout_s: float = 10.0


@dataclass(frozen=True)
class FrameBatch:
    """What one poll tick brought: ``bins`` (new min/max trace bins, or None), ``results``
    (new LiveResults, oldest first), ``lost`` (LostSamples notices), ``display_lost``
    (samples the display's own ring consumer missed this tick — display only), with the
    run's ``fs`` (Hz) and ``seconds_per_bin`` (s)."""

    fs: float
    seconds_per_bin: float
    bins: TraceBins | None
    results: tuple[LiveResult, ...] = ()
    lost: tuple[LostSamples, ...] = ()
    display_lost: int = 0


@dataclass
class _Run:
    session: LiveSession
    spec: RunSpec
    rig: RigConfig
    subscription: Any
    consumer: Any = None
    decimator: TraceDecimator | None = None
    seconds_per_bin: float = 0.0
    started_monotonic: float = field(default_factory=time.monotonic)


def rig_for(base: RigConfig, spec: RunSpec) -> RigConfig:
    """``base`` with the spec's preset, model and sample rate."""
    return replace(
        base,
        daq=replace(base.daq, rate_hz=float(spec.rate_hz)),
        analysis=replace(base.analysis, preset=spec.preset, model=spec.model),
    )


class EngineWorker(QObject):
    """The logic object in the engine process (see the module docstring). Signals carry plain
    (picklable) Python objects; slots are called by :func:`angvel.gui.engine_process.engine_main` for
    the window's commands."""

    runState = Signal(str)
    started = Signal(object)  # dict: fs_hz, run_id, record_path
    stopped = Signal(object)  # dict: ok, error, files, reason
    startFailed = Signal(str)
    frame = Signal(object)  # FrameBatch
    status = Signal(object)  # session.status() dict
    daqInfo = Signal(object)  # DeviceInfo
    ready = Signal()  # the fit processes are up: a start now waits only for the DAQ

    def __init__(self, rig: RigConfig, poll_hz: float = 30.0, status_hz: float = 5.0) -> None:
        super().__init__()
        self.rig = rig
        self.poll_ms = max(1, int(round(1000.0 / poll_hz)))
        self.status_ms = max(1, int(round(1000.0 / status_hz)))
        self._run: _Run | None = None
        self._probe: Any = None  # a DAQ driver opened by "connect" while no run is on
        self._probe_error = ""
        self._poll: QTimer | None = None
        self._status: QTimer | None = None
        self.polls = 0
        self._pool: Any = None  # the fit processes, kept from run to run
        self._pool_warm_up: list[Any] = []
        self._ready_check: QTimer | None = None

    # -- set-up in the thread ---------------------------------------------------------------------

    @Slot()
    def init(self) -> None:
        """Make the timers (in the worker's thread) and report the DAQ's state."""
        self._poll = QTimer(self)
        self._poll.setInterval(self.poll_ms)
        self._poll.timeout.connect(self._on_poll)
        self._status = QTimer(self)
        self._status.setInterval(self.status_ms)
        self._status.timeout.connect(self._on_status)
        self.runState.emit(RunState.IDLE.value)
        self.daqInfo.emit(self._daq_idle_info())
        try:
            self._start_pool()
        except ENGINE_ERRORS as exc:  # the first start tries again and reports it
            log.error("the fit processes did not start: %s", exc)
        self._ready_check = QTimer(self)
        self._ready_check.setInterval(100)
        self._ready_check.timeout.connect(self._check_ready)
        self._ready_check.start()

    def _check_ready(self) -> None:
        if self._pool is not None and not all(f.done() for f in self._pool_warm_up):
            return
        assert self._ready_check is not None
        self._ready_check.stop()
        self.ready.emit()

    # -- the fit processes ------------------------------------------------------------------------

    def _start_pool(self) -> None:
        # started while the window opens and kept for every run: a start does not wait for
        # processes to import the fitter, and no run begins with the cores busy spawning them
        if self._pool is None:
            self._pool, self._pool_warm_up = start_fit_pool(self.rig.processing.fit_workers)

    def _ready_pool(self) -> Any:
        self._start_pool()
        if self._pool_warm_up:
            warm, self._pool_warm_up = self._pool_warm_up, []
            try:
                wait_fit_pool(self._pool, warm)
            except BaseException:
                self._pool = None  # wait_fit_pool shut it down
                raise
        return self._pool

    def _drop_pool(self) -> None:
        pool, self._pool, self._pool_warm_up = self._pool, None, []
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)

    # -- DAQ probe ------------------------------------------------------------------------------

    def _daq_idle_info(self) -> DeviceInfo:
        d = self.rig.daq
        if self._probe is not None:
            ident = ""
            try:
                ident = str(self._probe.identity)
            except ENGINE_ERRORS:
                pass
            return DeviceInfo("DAQ", CONNECTED, ident, "", f"driver {d.driver}, idle (opened for a check)")
        return DeviceInfo("DAQ", FAILED if self._probe_error else DISCONNECTED, "", self._probe_error,
                          f"driver {d.driver}; opened by the run on start")

    @Slot()
    def connect_daq(self) -> None:
        """Open the rig's DAQ to read its identity (kept open until a run starts or disconnect)."""
        if self._run is not None or self._probe is not None:
            self.daqInfo.emit(self._daq_idle_info())
            return
        self.daqInfo.emit(DeviceInfo("DAQ", "connecting", "", "", f"driver {self.rig.daq.driver}"))
        drv = None
        try:
            drv = build_rig(self.rig).daq
            ident = drv.open()
            self._probe = drv
            self._probe_error = ""
            log.info("DAQ connected: %s", ident)
        except ENGINE_ERRORS as exc:
            self._probe_error = f"{type(exc).__name__}: {exc}"
            log.error("DAQ: connect failed: %s", exc)
            if drv is not None:
                _close_quietly(drv)
        self.daqInfo.emit(self._daq_idle_info())

    @Slot()
    def disconnect_daq(self) -> None:
        """Close the probe; during a run, stop the run (the run owns the DAQ)."""
        if self._run is not None:
            self.stop_run()
            return
        self._close_probe()
        self.daqInfo.emit(self._daq_idle_info())

    def _close_probe(self) -> None:
        drv, self._probe = self._probe, None
        if drv is not None:
            _close_quietly(drv)
            log.info("DAQ disconnected")

    @Slot()
    def simulate_daq_unplug(self) -> None:
        """Virtual bench: pull the simulated DAQ's cable (its pty goes away; the driver then
        reconnects or the run fails, by the rig's reconnect policy)."""
        dev = self._run.session.sim_device if self._run is not None else None
        if dev is None:
            log.warning("no simulated DAQ is running: nothing to unplug")
            return
        try:
            dev.unplug()
            log.warning("simulated DAQ unplugged")
        except ENGINE_ERRORS as exc:
            log.error("simulated DAQ unplug failed: %s", exc)

    # -- runs -----------------------------------------------------------------------------------

    @Slot(object)
    def start_run(self, spec: RunSpec) -> None:
        """Build and start a session for ``spec``; emits started or startFailed."""
        if self._run is not None:
            log.warning("a run is already on; start ignored")
            return
        self._close_probe()
        self.runState.emit(RunState.STARTING.value)
        self.daqInfo.emit(DeviceInfo("DAQ", RunState.STARTING.value, "", "", "opening the DAQ and the fit processes"))
        session = None
        try:
            rig = rig_for(self.rig, spec)
            record = recording_settings_for(rig, path=spec.record_path) if spec.record_path is not None else None
            if spec.record_path is not None:
                spec.record_path.parent.mkdir(parents=True, exist_ok=True)
            from angvel.instrument.regress.flowcal import FlowCalibrationSettings

            # a stated flow is simulated first: the run check then expects its share of
            # uncertain estimates (instrument/regress/flowcal.py; ~4 s, then from the cache)
            session = LiveSession(rig, driver=build_rig(rig).daq, record=record, executor=self._ready_pool(),
                                  flow_calibration=FlowCalibrationSettings.for_user())
            sub = session.subscribe("gui", capacity=512, policy="latest")
            t0 = time.monotonic()
            session.start()
            log.info("run started in %.1f s: %s at %.0f Hz, preset %s, model %s%s", time.monotonic() - t0,
                     rig.name, session.fs, spec.preset, spec.model,
                     f", recording to {spec.record_path}" if spec.record_path else "")
        except ENGINE_ERRORS as exc:
            msg = f"{type(exc).__name__}: {exc}"
            log.error("start failed: %s", msg)
            if session is not None:
                try:
                    session.stop(2.0)
                except ENGINE_ERRORS:
                    pass
            self.runState.emit(RunState.FAILED.value)
            self.daqInfo.emit(DeviceInfo("DAQ", FAILED, "", msg, f"driver {self.rig.daq.driver}"))
            self.startFailed.emit(msg)
            return
        run = _Run(session, spec, rig, sub)
        assert session.ring is not None
        run.consumer = session.ring.consumer("gui display")
        spb = max(1, int(round(spec.trace_seconds * session.fs / max(2, spec.trace_columns))))
        run.decimator = TraceDecimator(spb)
        run.seconds_per_bin = spb / session.fs
        self._run = run
        assert self._poll is not None and self._status is not None
        self._poll.start()
        self._status.start()
        self.runState.emit(RunState.RUNNING.value)
        self.started.emit({
            "fs_hz": session.fs,
            "run_id": session.meta.run_id if session.meta else "",
            "record_path": str(spec.record_path) if spec.record_path else None,
            "seconds_per_bin": run.seconds_per_bin,
        })
        self._on_status()

    @Slot()
    def stop_run(self) -> None:
        """Stop the run (DAQ, worker, recorder — the file is closed complete); emits stopped."""
        self._end_run("stopped by the user")

    def _end_run(self, reason: str) -> None:
        run, self._run = self._run, None
        if run is None:
            return
        assert self._poll is not None and self._status is not None
        self._poll.stop()
        self._status.stop()
        self.runState.emit(RunState.STOPPING.value)
        s = run.session
        ok = False
        err = ""
        try:
            ok = s.stop(run.spec.stop_timeout_s)
        except ENGINE_ERRORS as exc:
            err = f"{type(exc).__name__}: {exc}"
            log.error("stop failed: %s", err)
        if run.consumer is not None:
            run.consumer.close()
        run.subscription.close()
        failure = s.failed
        if failure is not None and not err:
            err = f"{type(failure).__name__}: {failure}"
        if err:  # the fit processes may be what failed: the next run gets new ones
            self._drop_pool()
        status = s.status()
        rec = status.get("recorder") or {}
        files = list(rec.get("files") or ([rec["path"]] if rec.get("path") else []))
        summary = {"ok": ok and not err, "error": err, "reason": reason, "files": files, "status": status}
        log.info("run %s (%s)%s", "stopped" if not err else "ended with an error", reason,
                 f"; recording {', '.join(files)}" if files else "")
        self.status.emit(status)
        final = RunState.FAILED if err else RunState.STOPPED
        self.runState.emit(final.value)
        d = status["daq"]
        self.daqInfo.emit(DeviceInfo("DAQ", FAILED if err else DISCONNECTED, d.get("identity", ""), err,
                                     f"driver {self.rig.daq.driver}; last run {d.get('samples', 0)} samples"))
        self.stopped.emit(summary)

    @Slot()
    def shutdown(self) -> None:
        """Stop any run, close the DAQ probe and end the fit processes (before the engine
        process ends)."""
        self._end_run("window closed")
        self._close_probe()
        self._drop_pool()

    # -- timers -----------------------------------------------------------------------------------

    def _on_poll(self) -> None:
        run = self._run
        if run is None:
            return
        self.polls += 1
        msgs = run.subscription.drain(2048)
        results = tuple(m for m in msgs if isinstance(m, LiveResult))
        lost = tuple(m for m in msgs if isinstance(m, LostSamples))
        bins: list[TraceBins] = []
        display_lost = 0
        cons = run.consumer
        assert run.decimator is not None
        budget = int(2 * run.session.fs)  # at most 2 s of samples per tick (catch-up bound)
        while cons.behind > 0 and budget > 0:
            rd = cons.read(min(budget, 1 << 18), 1e-3)
            if rd is None or rd.samples.size == 0:
                break
            budget -= rd.samples.size
            if rd.overrun is not None:
                display_lost += rd.overrun.n_samples
            b = run.decimator.feed(rd.first_index, rd.samples)
            if b is not None:
                bins.append(b)
        merged = _merge_bins(bins)
        if merged is not None or results or lost:
            self.frame.emit(FrameBatch(run.session.fs, run.seconds_per_bin, merged, results, lost, display_lost))
        if self._ended_by_itself(run.session):
            self._end_run("the run ended by itself")

    @staticmethod
    def _ended_by_itself(s: LiveSession) -> bool:
        src, wk = s.source, s.worker
        if src is not None and src.state in FINAL_STATES:
            return True
        return wk is not None and wk.state is RunState.FAILED

    def _on_status(self) -> None:
        run = self._run
        if run is None:
            return
        st = run.session.status()
        self.status.emit(st)
        d = st["daq"]
        detail = (f"{d['sample_rate_hz'] / 1e3:.1f} kS/s of {d['fs_hz'] / 1e3:g}; lost {d['lost_samples']}, "
                  f"reconnects {d['reconnects']}")
        err = st.get("last_error") or ""
        self.daqInfo.emit(DeviceInfo("DAQ", d["state"], d.get("identity", ""), err, detail))


def _merge_bins(parts: list[TraceBins]) -> TraceBins | None:
    import numpy as np

    if not parts:
        return None
    if len(parts) == 1:
        return parts[0]
    # consecutive unless the display consumer overran; keep the last contiguous stretch
    last = [parts[-1]]
    for p in reversed(parts[:-1]):
        if p.first_bin + p.n == last[0].first_bin:
            last.insert(0, p)
        else:
            break
    return TraceBins(last[0].first_bin, np.concatenate([p.lo for p in last]), np.concatenate([p.hi for p in last]))


def _close_quietly(drv: Any) -> None:
    try:
        drv.close()
    except ENGINE_ERRORS as exc:
        log.warning("DAQ close failed: %s", exc)
