"""A live session: one run of DAQ → ring → (recorder, processing worker) → results bus.

:class:`LiveSession` builds the parts from a rig, starts them in order (fit pool and file
ready before the DAQ starts, so sample 0 reaches every consumer), reports a status snapshot
(what ``measure`` prints and the daemon writes), and stops them in order within a deadline::

    DAQ stop + close → ring closed → worker drains and publishes → bus ended → recorder
    writes the rest and closes its file

A simulated DAQ's flow truth is kept (:attr:`LiveSession.truth`) so results can be scored.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import threading
import time
from collections import deque
from dataclasses import asdict, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from angvel.drivers.daq import DaqDriver
from angvel.instrument.acquire.bus import FullPolicy, ResultsBus, Subscription
from angvel.instrument.acquire.errors import SessionError
from angvel.instrument.acquire.model import load_predictor
from angvel.instrument.acquire.recorder import Recorder, RecordingSettings
from angvel.instrument.acquire.h5layout import RunMetadata, detector_settings_to_dict, software_versions
from angvel.instrument.acquire.results import LiveResult, OmegaPredictor
from angvel.instrument.acquire.rig import RigConfig
from angvel.instrument.acquire.ring import RingBuffer
from angvel.instrument.acquire.source import DaqSettings, DaqSource, ReconnectPolicy
from angvel.instrument.acquire.state import FINAL_STATES, RunState, StateMachine
from angvel.instrument.acquire.worker import ProcessingSettings, ProcessingWorker, start_fit_pool, wait_fit_pool
from angvel.instrument.checks import positive_float
from angvel.instrument.signal.detector import DetectorSettings
from angvel.instrument.signal.features import FeatureSchema
from angvel.instrument.signal.presets import get_preset
from angvel.instrument.sim.sampler import probe_reach
from angvel.instrument.sim.scene import Scene
from angvel.instrument.sim.stream import TransitTruth

if TYPE_CHECKING:
    from angvel.instrument.regress.aggregate import AxisGeometry
    from angvel.instrument.regress.flowcal import FlowCalibrationSettings, FlowPoint, FlowSimulation
    from angvel.instrument.sim.flow import FlowField

log = logging.getLogger(__name__)

#: Recent estimates in the status snapshot.
STATUS_RECENT = 10


def recording_settings_for(rig: RigConfig, *, path: Path | None = None, directory: Path | None = None) -> RecordingSettings:
    """Recording settings from the rig's ``[recording]`` section, into one file (``path``) or
    a directory (``directory``, default the rig's)."""
    r = rig.recording
    return RecordingSettings(
        path=path,
        directory=None if path is not None else (directory or (Path(r.directory) if r.directory else None)),
        flush_interval_s=r.flush_interval_s,
        rotate_bytes=None if r.rotate_mb is None else int(r.rotate_mb * 2**20),
        rotate_s=None if r.rotate_minutes is None else r.rotate_minutes * 60.0,
        min_free_bytes=int(r.min_free_mb * 2**20),
        fsync=r.fsync,
    )


class LiveSession:
    """One live run (see the module docstring). A context manager: leaving it stops the run.

    rig: what to run; driver: the rig's DAQ driver, closed (the session opens, runs and
    closes it; the command-line layer makes it from the rig file with
    :func:`angvel.drivers.compose.build_rig`, tests and benchmarks may give any other);
    record: recording settings (None: no recording); predictor: Ω regressor
    (default: the rig's model); executor: a fit pool to share (else the worker makes one);
    detector: detector settings to use (else derived from the scene for the DAQ's rate —
    ~0.5 s); max_samples: end the run after this many samples; throttle_hz: pace a
    free-running DAQ (benchmarks); processing: worker settings (default from the rig);
    flow_calibration: simulate the run's stated flow before acquiring
    (:mod:`angvel.instrument.regress.flowcal`; None: not) — with a model and a flow about one
    axis (the simulated DAQ's, else the scene's ``[flow]``) the first point is simulated while
    the DAQ is open and idle (:attr:`flow_point`, :attr:`flow_simulation`), and the run check
    expects that flow's share of uncertain estimates.
    """

    def __init__(
        self,
        rig: RigConfig,
        *,
        driver: DaqDriver,
        record: RecordingSettings | None = None,
        predictor: OmegaPredictor | None = None,
        executor: cf.Executor | None = None,
        detector: DetectorSettings | None = None,
        max_samples: int | None = None,
        throttle_hz: float | None = None,
        processing: ProcessingSettings | None = None,
        flow_calibration: FlowCalibrationSettings | None = None,
    ) -> None:
        self.rig = rig
        self.flow_calibration = flow_calibration
        #: The stated flow, ready to simulate, and its first point (None: not simulated).
        self.flow_simulation: FlowSimulation | None = None
        self.flow_point: FlowPoint | None = None
        self.record_settings = record
        self._driver = driver
        self._predictor = predictor
        self._predictor_given = predictor is not None
        self._executor = executor
        self._own_executor = False
        self._detector = detector
        self.max_samples = max_samples
        self.throttle_hz = throttle_hz
        self.processing_settings = processing or ProcessingSettings(
            fit_workers=rig.processing.fit_workers,
            max_queued_bursts=rig.processing.max_queued_bursts,
            max_pending=max(1024, rig.processing.max_queued_bursts),
        )
        self.sm = StateMachine("live session")
        self.source: DaqSource | None = None
        self.worker: ProcessingWorker | None = None
        self.recorder: Recorder | None = None
        self.ring: RingBuffer | None = None
        self.bus = ResultsBus()
        self.scene: Scene | None = None
        self.meta: RunMetadata | None = None
        self.error: BaseException | None = None
        self.stopped_unix: float | None = None
        self._sim_device: Any = None
        self._ended = threading.Event()
        self._rates: deque[tuple[float, int, int]] = deque(maxlen=16)

    # -- life cycle ---------------------------------------------------------------------------

    @property
    def state(self) -> RunState:
        """The session's :class:`RunState`."""
        return self.sm.state

    def __enter__(self) -> LiveSession:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self, timeout_s: float = 60.0) -> None:
        """Open the DAQ, start the fit pool, the recorder and the worker, then start acquiring.
        Raises SessionError (DAQ or fit pool, a model the scene does not fit), RecorderError
        (file), SceneError or ParameterError (scene, model), and leaves nothing running when it
        raises."""
        self.sm.move(RunState.STARTING)
        try:
            self._start(timeout_s)
        except BaseException as exc:
            self.error = exc
            self._teardown()
            if self.sm.state not in FINAL_STATES:
                self.sm.move(RunState.FAILED)
            raise
        self.sm.move(RunState.RUNNING)

    def _start(self, timeout_s: float) -> None:
        rig = self.rig
        a = rig.analysis
        warm_up = None
        if self._executor is None:  # fit processes start while the DAQ opens and the detector is tuned
            self._executor, warm_up = start_fit_pool(self.processing_settings.fit_workers)
            self._own_executor = True
        self.scene = a.load_scene()  # a name, a path or an inline table
        preset = get_preset(a.preset)
        if not self._predictor_given:
            self._predictor = load_predictor(a.model)
        slots = self.scene.fit_slots
        wanted = getattr(self._predictor, "schema_id", None)  # a model declares its schema
        schema = FeatureSchema.from_id(wanted) if wanted else FeatureSchema(slots=slots)
        if schema.slots != slots:
            raise SessionError(f"the model wants {schema.id}, but scene {self.scene.name!r} has {slots} Gaussian slots")
        trained = getattr(self._predictor, "trained_preset", None)
        if trained and trained != preset.name:
            raise SessionError(
                f"model {a.model!r} was trained on features of fitter preset {trained!r}; preset "
                f"{preset.name!r} gives features it has never seen (use preset {trained!r} or another model)"
            )
        driver = self._driver
        d = rig.daq
        ring = RingBuffer(max(1 << 16, int(rig.processing.ring_seconds * d.rate_hz)))
        self.ring = ring
        self.source = DaqSource(
            driver,
            ring,
            DaqSettings(d.rate_hz, d.range_v, d.channel),
            max_samples=self.max_samples,
            throttle_hz=self.throttle_hz,
            reconnect=ReconnectPolicy(d.reconnect_attempts, d.reconnect_first_delay_s, d.reconnect_max_delay_s),
        )
        self.source.open(timeout_s)
        self._sim_device = getattr(driver, "device", None)
        fs = self.source.fs
        det = self._detector
        if det is None:
            det = DetectorSettings.for_scene(self.scene, fs=fs, tail_seed=a.tail_seed)
        elif det.fs != fs:
            raise SessionError(f"detector settings are for {det.fs:g} Hz but the DAQ samples at {fs:g} Hz")
        if det.saturation_v is None and not self.source.sample_float32:
            # ADC codes end at the input range: a burst that reaches it is clipped and rejected.
            # (A DAQ streaming float volts says nothing of where it clips: the simulated serial
            # DAQ's F32 frames carry the scene's units unclipped.)
            det = replace(det, saturation_v=float(getattr(self.source.config, "range_v", d.range_v)))
        self._detector = det
        measured = self.scene.with_fs(fs)  # the scene as measured, at the DAQ's rate
        if hasattr(self._predictor, "check_scene"):  # refuse another probe or rate; flag outside the envelope
            self._predictor.check_scene(measured.content_hash(), self.scene.name, measured)
        if self.flow_calibration is not None:
            self._simulate_stated_flow(measured, preset.name)
        self.meta = RunMetadata(
            run_id=RunMetadata.new_id(),
            start_unix=time.time(),
            fs_hz=fs,
            scene_name=self.scene.name,
            scene_hash=measured.content_hash(),  # what a model's scene hash is checked against
            scene=measured.to_dict(),
            preset=preset.as_dict(),
            model=a.model if not self._predictor_given else getattr(self._predictor, "name", type(self._predictor).__name__),
            detector=detector_settings_to_dict(det),
            schema=schema.as_dict(),
            daq={
                "driver": d.driver,
                "identity": self.source.identity,
                "rate_hz": fs,
                "range_v": getattr(self.source.config, "range_v", d.range_v),
                "channel": getattr(self.source.config, "channel", d.channel),
                "float32_samples": self.source.sample_float32,
            },
            rig=rig.to_dict(),
            processing=asdict(self.processing_settings),
            versions=software_versions(),
            model_identity=self.model_identity,
        )
        if warm_up is not None:
            assert isinstance(self._executor, cf.ProcessPoolExecutor)
            wait_fit_pool(self._executor, warm_up, max(timeout_s, 60.0))
        self.worker = ProcessingWorker(
            ring, self.bus, det, preset, schema,
            predictor=self._predictor,
            settings=self.processing_settings,
            executor=self._executor,
        )
        if self.record_settings is not None:
            self.recorder = Recorder(
                ring, self.bus, self.record_settings, self.meta,
                encoding="float32" if self.source.sample_float32 else "float64",
                slots=schema.slots, n_features=len(schema), n_reparam=max(0, preset.n_reparam - 1),
            )
            self.recorder.start()
        self.worker.start()
        self.source.start()
        if not self.source.sm.wait_for({RunState.RUNNING} | FINAL_STATES, timeout_s):
            raise SessionError(f"DAQ did not start within {timeout_s:g} s")
        if self.source.state is RunState.FAILED:
            raise SessionError(f"DAQ failed to start: {self.source.error}") from self.source.error

    def wait(self, timeout_s: float) -> bool:
        """Block at most ``timeout_s`` (s); True if the run has ended by itself (the DAQ
        reached ``max_samples`` or failed, or the worker failed)."""
        src = self.source
        if src is None:
            return True
        deadline = time.monotonic() + timeout_s
        while True:
            if src.state in FINAL_STATES or (self.worker is not None and self.worker.state is RunState.FAILED):
                return True
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            src.sm.wait_for(FINAL_STATES, min(remaining, 0.25))

    @property
    def failed(self) -> BaseException | None:
        """The error that ends the run (DAQ or worker failure), or None. A recorder failure is
        not one: processing goes on without it."""
        if self.error is not None:
            return self.error
        if self.source is not None and self.source.state is RunState.FAILED:
            return self.source.error
        if self.worker is not None and self.worker.state is RunState.FAILED:
            return self.worker.error
        return None

    def stop(self, timeout_s: float = 2.0) -> bool:
        """Stop the run within ``timeout_s`` (s): the DAQ stops, the worker publishes what is
        pending (fits not done in time are ``skipped: stopped``), the recorder closes its file.
        Returns True if everything stopped in time. Idempotent."""
        if self.sm.state in FINAL_STATES:
            return True
        if self.sm.state is RunState.IDLE:
            self.sm.move(RunState.STOPPED)
            return True
        deadline = time.monotonic() + positive_float("timeout_s", timeout_s)
        self.sm.move_if({RunState.RUNNING, RunState.STARTING}, RunState.STOPPING)
        ok = self._teardown(deadline)
        self.stopped_unix = time.time()
        if self.failed is not None:
            self.sm.move_if({RunState.STOPPING}, RunState.FAILED)
        else:
            self.sm.move_if({RunState.STOPPING}, RunState.STOPPED)
        return ok

    def _teardown(self, deadline: float | None = None) -> bool:
        if deadline is None:
            deadline = time.monotonic() + 2.0

        def left(share: float = 1.0) -> float:
            return max(0.05, (deadline - time.monotonic()) * share)

        ok = True
        if self.source is not None:
            ok &= self.source.stop(left(0.4))
        if self.ring is not None:
            self.ring.close()  # also if the DAQ thread hangs: consumers drain and end
        if self.worker is not None:
            if self.worker.state is RunState.IDLE:
                self.worker.sm.move(RunState.STOPPED)
            else:
                ok &= self.worker.finish(left(0.7))
        self.bus.end()
        if self.recorder is not None:
            if self.recorder.state is RunState.IDLE:
                self.recorder.sm.move(RunState.STOPPED)
            else:
                ok &= self.recorder.finish(left())
        if self._own_executor and self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._own_executor = False
        self._ended.set()
        return ok

    # -- what the run shows -------------------------------------------------------------------

    def subscribe(self, name: str, capacity: int = 256, policy: FullPolicy | str = FullPolicy.LATEST) -> Subscription:
        """A bus subscription for a display or logger (default: keep the latest 256). Subscribe
        before :meth:`start` to see every result of the run."""
        return self.bus.subscribe(name, capacity, policy)

    @property
    def fs(self) -> float:
        """The run's sample rate (Hz)."""
        return self.source.fs if self.source is not None else float(self.rig.daq.rate_hz)

    @property
    def model_identity(self) -> dict | None:
        """The Ω model's ``{"name", "sha256"}`` (:attr:`OmegaModel.identity`: its card's name,
        the SHA-256 of its .onnx file); None without a model or for a predictor that has none."""
        ident = getattr(self._predictor, "identity", None)
        return dict(ident) if isinstance(ident, dict) else None

    @property
    def stated_conditions(self) -> dict | None:
        """The run conditions the Ω model is told (:attr:`ModelPredictor.stated_conditions`:
        what the run's scene fixes); None without a model or for a model not told them."""
        told = getattr(self._predictor, "stated_conditions", None)
        return dict(told) if isinstance(told, dict) else None

    @property
    def sim_device(self) -> Any:
        """The simulated DAQ device behind a ``sim-serial`` driver (its fault log, sessions and
        flows), or None for real hardware."""
        return self._sim_device

    @property
    def truth(self) -> list[TransitTruth] | None:
        """A simulated DAQ's flow truth in run sample indices (one device session only), else
        None. The device's endless flow keeps only its latest transits
        (:data:`~angvel.instrument.sim.stream.ENDLESS_TRUTH_KEPT`): follow a long run with
        :meth:`truth_since`."""
        found = self._sim_flow()
        if found is None:
            return None
        flow, shift = found
        return [replace(t, start=t.start - shift, stop=t.stop - shift) for t in list(flow.truth)]

    def _sim_flow(self) -> tuple[Any, int] | None:
        """The simulated device's flow of this run's one device session and the session's
        first sample in the flow's indices, or None (no simulated device, several sessions, or
        a device that samples a detector's light instead of a flow: its session's flow is -1)."""
        core = getattr(self._sim_device, "core", None)
        if core is None:
            return None
        sessions = core.sessions
        if len(sessions) != 1 or sessions[0].flow < 0:
            return None
        s = sessions[0]
        return core.flows[s.flow], s.world_start

    @property
    def flow_truth(self) -> dict | None:
        """A simulated DAQ's flow about one axis (one device session only): ``kind``,
        ``truth_omega`` (the flow's Ω at the probe, rad/s, signed like the orbits) and
        ``particle_mean_factor`` (:meth:`~angvel.instrument.sim.flow.FlowField.particle_mean_factor`);
        None for independent orbits or without a simulated flow."""
        found = self._sim_flow()
        if found is None or found[0].probe_omega is None:
            return None
        stream = found[0]
        v = stream.scene.flow.velocity
        return {"kind": v.kind, "truth_omega": stream.probe_omega,
                "particle_mean_factor": v.particle_mean_factor(probe_reach(stream.scene))}

    def stated_flow_scene(self, fs: float) -> Scene | None:
        """The run's stated flow as a scene at ``fs`` Hz: the analysis scene — what the run
        declares its experiment to be — with the flow about one axis that the simulated DAQ
        streams (the virtual bench's ``--flow``), else with the analysis scene's own ``[flow]``;
        None without a flow about one axis (or before :meth:`start` has loaded the scene). The
        simulated DAQ's other conditions (its noise, particles, beam) are not taken: a lab does
        not know them, and the run check is there to notice them."""
        velocity = self._stated_velocity()
        if self.scene is None or velocity is None:
            return None
        return replace(self.scene, flow=replace(self.scene.flow, velocity=velocity)).with_fs(fs)

    def _stated_velocity(self) -> FlowField | None:
        """The stated flow about one axis (a FlowField): the simulated DAQ's, else the analysis
        scene's; None without one. The one rule for the simulation and the axis geometry."""
        core_scene = getattr(getattr(self._sim_device, "core", None), "scene", None)
        for scene in (core_scene, self.scene):
            if scene is not None and not scene.flow.velocity.is_orbits:
                return scene.flow.velocity
        return None

    def _simulate_stated_flow(self, measured: Scene, preset: str) -> None:
        from angvel.instrument.errors import AngvelError
        from angvel.instrument.regress.flowcal import FlowSimulation

        model = getattr(self._predictor, "model", None)
        stated = self.stated_flow_scene(measured.fs)
        settings = self.flow_calibration
        if model is None or stated is None or settings is None:
            return
        try:
            sim = FlowSimulation(model, stated, measured, preset, n_transits=settings.n_transits,
                                 cache_dir=settings.cache_dir, workers=settings.workers)
            point = sim.point(sim.stated_omega)
        except AngvelError as exc:  # the run goes on; its flow is then calibrated from the card
            log.warning("the stated flow could not be simulated (%s): the flow's Ω is calibrated from the model card", exc)
            return
        self.flow_simulation, self.flow_point = sim, point
        if point.n_estimates and hasattr(self._predictor, "expect_flow"):
            self._predictor.expect_flow(point.uncertain_fraction, point.n_estimates, sim.kind, point.shape)
        log.info("the stated %s flow simulated at %g rad/s (%d transits, %.1f s): %.0f %% of its estimates are "
                 "less certain than the model's trust limit", sim.kind, point.omega, point.n_transits,
                 point.seconds, 100 * point.uncertain_fraction)

    @property
    def flow_axis(self) -> AxisGeometry | None:
        """Where the flow's rotation axis is, as the experiment states it (D, φ and their
        tolerances, :class:`~angvel.instrument.regress.aggregate.AxisGeometry`): the simulated
        device's flow about one axis, else the analysis scene's ``[flow]`` when it is a flow
        about one axis (a lab states its axis there); None otherwise — the flow that
        :meth:`stated_flow_scene` simulates."""
        from angvel.instrument.regress.aggregate import AxisGeometry

        v = self._stated_velocity()
        if v is None:
            return None
        return AxisGeometry(v.axis_D, v.axis_phi, v.axis_D_tolerance, v.axis_phi_tolerance)

    def truth_since(self, k: int) -> tuple[list[TransitTruth], int] | None:
        """The simulated flow's transits from the ``k``-th one scheduled on (run sample
        indices) and the number to pass next time, or None without a simulated flow (as
        :attr:`truth`). Lets a scorer follow the truth as it grows without copying all of it;
        transits the flow no longer keeps are skipped (call it more often than the flow
        schedules :data:`~angvel.instrument.sim.stream.ENDLESS_TRUTH_KEPT` / 2 transits)."""
        found = self._sim_flow()
        if found is None:
            return None
        flow, shift = found
        kept = flow.truth[:]  # one copy of the list (the device thread appends)
        if not kept or kept[-1].index < k:
            return [], k
        new = kept[max(0, k - kept[0].index):]  # `index` counts every transit scheduled
        return [replace(t, start=t.start - shift, stop=t.stop - shift) for t in new], kept[-1].index + 1

    def recent_results(self) -> list[LiveResult]:
        """The last results published (newest last)."""
        return list(self.worker.recent) if self.worker is not None else []

    def status(self) -> dict:
        """A JSON-ready snapshot: state, DAQ (rate achieved, samples, lost), processing
        (bursts, acceptance, skipped, queue, overruns, latency), recorder, recent estimates,
        rates over the last seconds, last error."""
        now = time.time()
        src, wk, rec = self.source, self.worker, self.recorder
        st = wk.stats if wk is not None else None
        samples = src.stats.samples if src is not None else 0
        bursts = st.bursts if st is not None else 0
        mono = time.monotonic()
        self._rates.append((mono, samples, bursts))
        # rates over the last ~5 s: from the oldest snapshot at most 5 s old, or else the
        # one before this (status may be asked for seldom)
        older = list(self._rates)[:-1]
        recent = [e for e in older if mono - e[0] <= 5.0]
        t0, s0, b0 = recent[0] if recent else (older[-1] if older else (mono, samples, bursts))
        dt = mono - t0
        started = src.started_unix if src is not None else None
        lat = st.latency_percentiles() if st is not None else None
        lat_recent = st.recent_latency_percentiles() if st is not None else None
        errors = [e for e in (self.failed, rec.error if rec else None) if e is not None]
        published = st.published if st is not None else 0
        accepted = st.accepted if st is not None else 0
        ident = self.model_identity or {}
        out: dict[str, Any] = {
            "state": self.sm.state.value,
            "time_unix": now,
            "started_unix": started,
            "elapsed_s": (now - started) if started else 0.0,
            "rig": self.rig.name,
            "model": ident.get("name"),
            "model_sha256": ident.get("sha256"),
            "stated_conditions": self.stated_conditions,
            "daq": {
                "driver": self.rig.daq.driver,
                "identity": src.identity if src else "",
                "state": src.state.value if src else "idle",
                "fs_hz": self.fs,
                "sample_rate_hz": src.achieved_rate_hz() if src else 0.0,
                "samples": samples,
                "lost_samples": src.stats.lost_samples if src else 0,
                "gaps": src.stats.gaps if src else 0,
                "reconnects": src.stats.reconnects if src else 0,
            },
            "processing": None,
            "recorder": rec.status() if rec is not None else None,
            "rates": {
                "samples_per_s": (samples - s0) / dt if dt > 0 else 0.0,
                "bursts_per_s": (bursts - b0) / dt if dt > 0 else 0.0,
                "window_s": dt,
            },
            "last_estimates": [],
            "last_error": str(errors[-1]) if errors else None,
        }
        if st is not None and wk is not None:
            out["processing"] = {
                "state": wk.state.value,
                "bursts": st.bursts,
                "published": published,
                "accepted": accepted,
                "rejected": st.rejected,
                "skipped_overload": st.skipped_overload,
                "skipped_stopped": st.skipped_stopped,
                "acceptance": accepted / published if published else 0.0,
                "queued_fits": st.queued_fits,
                "overruns": st.overruns,
                "lost_samples": st.lost_samples,
                "predict_errors": st.predict_errors,
                "run_warning": st.run_warning,
                "tracer_radius_px": st.tracer_radius_px,
                "latency_p50_s": lat[0] if lat else None,
                "latency_p99_s": lat[1] if lat else None,
                "latency_recent_p50_s": lat_recent[0] if lat_recent else None,
                "latency_recent_p99_s": lat_recent[1] if lat_recent else None,
                "reasons": dict(st.reasons),
            }
            fs = self.fs
            out["last_estimates"] = [
                {
                    "sequence": r.sequence,
                    "start": r.burst.start,
                    "t_s": r.burst.start / fs,
                    "status": r.status.value,
                    "reason": r.reason,
                    "omega": r.omega,
                    "omega_std": r.omega_std,
                    "R": r.R,
                }
                for r in list(wk.recent)[-STATUS_RECENT:]
            ]
        overruns = (st.overruns if st else 0) + (rec.status()["overruns"] if rec else 0)
        lost = (src.stats.lost_samples if src else 0) + (st.lost_samples if st else 0)
        if rec is not None:
            lost += rec.status()["lost_samples"]
        out["overruns"] = overruns
        out["lost_samples"] = lost
        return out
