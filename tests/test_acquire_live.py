"""The whole live path on the simulated serial DAQ (pty, pyserial, the real driver): live
results equal the recording and its offline re-analysis; overload marks bursts
``skipped: overload`` with counts while the raw data is kept; DAQ gaps are recorded exactly;
the predictor is batched; a recorder that stops does not stop processing; the measure
command runs on the virtual bench."""

from __future__ import annotations

import math
import re
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from angvel.drivers.compose import build_rig
from angvel.drivers.daq.sim.core import FaultPlan
from angvel.instrument.acquire.bus import FullPolicy
from angvel.instrument.acquire.measure import ResultDigest, RunTally, score_against_truth, student_t_interval
from angvel.instrument.acquire.recorder import RecordingSettings
from angvel.instrument.acquire.recording import analyze_recording, open_recording
from angvel.instrument.acquire.results import FLAG_PREDICTOR_ERROR, REASON_OVERLOAD, LiveResult
from angvel.instrument.acquire.rig import RigConfig, virtual_bench
from angvel.instrument.acquire.session import LiveSession
from angvel.instrument.acquire.state import RunState
from angvel.instrument.acquire.worker import ProcessingSettings
from angvel.instrument.signal.features import FeatureSchema
from angvel.instrument.sim.scene import load_scene
from angvel.instrument.sim.stream import FlowStream

DEADLINE_S = 60.0  # generous: a loaded 2-core machine
ROOT = Path(__file__).resolve().parents[1]


pytestmark = pytest.mark.usefixtures("no_leaked_threads_or_processes")


def same(a, b) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def without_latency(rec: dict) -> dict:
    rec = dict(rec)
    rec.pop("latency_s")
    return rec


def bench(seed: int, preset: str = "fast", model: str = "none", **options) -> RigConfig:
    rig = virtual_bench(seed=seed, paced=False, frame_samples=1024, preset=preset, model=model)
    return replace(rig, daq=replace(rig.daq, options={**rig.daq.options, **options}))


def live_session(rig: RigConfig, **options) -> LiveSession:
    """A session of ``rig`` on the DAQ the rig composition makes for it."""
    return LiveSession(rig, driver=build_rig(rig).daq, **options)


def run(session: LiveSession, sub_capacity: int = 1 << 14) -> list[LiveResult]:
    """Start, run to max_samples, stop; the results published, in order."""
    sub = session.subscribe("test", sub_capacity, FullPolicy.BLOCK)
    session.start()
    try:
        assert session.wait(DEADLINE_S), "the run did not reach max_samples in time"
    finally:
        assert session.stop(10.0)
    return [m for m in sub.drain() if isinstance(m, LiveResult)]


def device_stream(seed: int, n: int) -> np.ndarray:
    flow = FlowStream(load_scene("paper").with_fs(100_000.0), np.random.default_rng(seed))
    return flow.read(n).astype(np.float32)


def test_live_results_equal_the_recording_and_its_offline_reanalysis(tmp_path, pool, paper_detector_settings):
    path = tmp_path / "run.h5"
    n = 600_000
    session = live_session(
        bench(8), record=RecordingSettings(path=path, flush_interval_s=0.3), executor=pool,
        detector=paper_detector_settings, max_samples=n, throttle_hz=400_000.0,
        processing=ProcessingSettings(max_queued_bursts=1024, max_pending=2048),
    )
    live = run(session)
    assert session.state is RunState.STOPPED and session.failed is None
    st = session.status()
    assert st["daq"]["samples"] == n and st["overruns"] == 0 and st["lost_samples"] == 0
    assert [r.sequence for r in live] == list(range(len(live))) and len(live) >= 60
    assert all(r.latency_s is not None and r.latency_s >= 0 for r in live)
    fs = session.fs
    with open_recording(path) as rec:
        assert rec.complete and len(rec.signal) == n and rec.lost == []
        raw = rec.signal.dataset[:]
        assert np.array_equal(raw.view(np.uint32), device_stream(8, n).view(np.uint32))
        recorded = rec.results
        offline = [r.to_json(rec.fs) for r in analyze_recording(rec)]
    live_json = [without_latency(r.to_json(fs)) for r in live]
    assert same(live_json, [without_latency(r) for r in recorded])
    assert same(live_json, [without_latency(r) for r in offline])
    # scored against the simulated flow by sample index
    score = score_against_truth([ResultDigest.of(r) for r in live], session.truth, n)
    assert score.transits >= 60 and score.missed == 0 and score.spurious == 0
    assert sum(r.accepted for r in live) >= 0.9 * len(live)
    # the streaming scorer measure uses, following the device's truth as it grows, agrees
    transits, k = session.truth_since(0)
    assert [t.start for t in transits] == [t.start for t in session.truth] and k == len(transits)
    assert session.truth_since(k) == ([], k)
    tally = RunTally(truth=True)
    j = 0
    for r in live:  # each transit arrives just before the first burst that reaches it
        while j < len(transits) and transits[j].start < r.burst.core_stop:
            tally.add_transits([transits[j]])
            j += 1
        tally.add(ResultDigest.of(r))
    tally.add_transits(transits[j:])
    streamed = tally.scorer.finish(n)
    for name in ("transits", "detected", "missed", "split", "merged", "spurious"):
        assert getattr(streamed, name) == getattr(score, name), name


def test_overload_marks_bursts_skipped_with_counts_and_keeps_the_raw_data(tmp_path, pool, paper_detector_settings):
    path = tmp_path / "overload.h5"
    n = 500_000
    session = live_session(
        bench(9, preset="accurate"), record=RecordingSettings(path=path), executor=pool,
        detector=paper_detector_settings, max_samples=n,
        processing=ProcessingSettings(max_queued_bursts=1, max_pending=1024),
    )
    live = run(session)
    p = session.status()["processing"]
    skipped = [r for r in live if r.reason == REASON_OVERLOAD]
    assert p["skipped_overload"] == len(skipped) > 0
    assert all(r.status.value == "skipped" and r.analysis.fit is None for r in skipped)
    assert [r.sequence for r in live] == list(range(len(live))) == list(range(p["bursts"]))
    assert p["published"] == p["accepted"] + p["rejected"] + p["skipped_overload"] + p["skipped_stopped"]
    with open_recording(path) as rec:
        assert rec.complete and len(rec.signal) == n and rec.lost == []
        assert sum(r["reason"] == REASON_OVERLOAD for r in rec.results) == len(skipped)
        # the skipped bursts are in the raw data: offline they are fitted
        offline = {r.burst.start: r for r in analyze_recording(rec, preset="fast")}
    refitted = [offline[r.burst.start] for r in skipped]
    assert sum(r.accepted for r in refitted) >= 0.8 * len(refitted)


def test_daq_gaps_are_recorded_exactly(tmp_path, pool, paper_detector_settings):
    path = tmp_path / "gaps.h5"
    frame = 1024
    session = live_session(
        bench(10, faults=FaultPlan(drop=frozenset({20, 33}))), record=RecordingSettings(path=path),
        executor=pool, detector=paper_detector_settings, max_samples=300_000, throttle_hz=400_000.0,
    )
    live = run(session)
    destroyed = session.sim_device.destroyed(0)
    assert destroyed == [(20 * frame, 21 * frame), (33 * frame, 34 * frame)]
    assert session.status()["daq"]["lost_samples"] == 2 * frame
    with open_recording(path) as rec:
        daq_lost = [(r["start"], r["stop"]) for r in rec.lost if r["kind"] == "daq"]
        assert daq_lost == destroyed
        x = rec.signal[:]
        for a, b in destroyed:
            assert np.isnan(x[a:b]).all() and np.isfinite(x[a - 1]) and np.isfinite(x[b])
        assert np.isfinite(np.delete(x, np.r_[20 * frame : 21 * frame, 33 * frame : 34 * frame])).all()
    for r in live:  # a burst touching a lost range is rejected with a reason, never fitted on NaN
        b = r.burst
        if any(b.start < hi and b.stop > lo for lo, hi in destroyed):
            assert not r.accepted and "non-finite" in r.reason


class LinearPredictor:
    """A stand-in regressor that asks for feature schema v2: Ω is a fixed linear function of
    three features (r², the rect-effective time and the log core duration)."""

    schema_id = "angvel.features.v2/8"

    def __init__(self) -> None:
        self.batches: list[int] = []

    @staticmethod
    def omega(features: np.ndarray) -> np.ndarray:
        return 100.0 + 900.0 * features[:, 0] + 1e3 * features[:, 2] + 10.0 * features[:, -1]

    def predict(self, features: np.ndarray, *, n_samples=None, reparam=None) -> dict:
        assert n_samples.shape == (features.shape[0],) and len(reparam) == features.shape[0]
        assert features.ndim == 2 and features.shape[1] == len(FeatureSchema.from_id(self.schema_id)) == 62
        self.batches.append(features.shape[0])
        n = features.shape[0]
        return {"omega": self.omega(features), "omega_std": np.full(n, 7.0), "R": np.full(n, 400.0),
                "flags": np.zeros(n, dtype=np.int64)}


def test_the_predictor_is_batched_and_omega_is_recorded(tmp_path, pool, paper_detector_settings):
    path = tmp_path / "omega.h5"
    predictor = LinearPredictor()
    session = live_session(
        bench(11), record=RecordingSettings(path=path), executor=pool, detector=paper_detector_settings,
        predictor=predictor, max_samples=400_000, processing=ProcessingSettings(max_queued_bursts=1024),
    )
    live = run(session)
    accepted = [r for r in live if r.accepted]
    assert len(accepted) >= 40 and sum(predictor.batches) == len(accepted) and max(predictor.batches) > 1
    feats = np.stack([r.analysis.features for r in accepted])
    assert np.array_equal([r.omega for r in accepted], LinearPredictor.omega(feats))
    assert all(r.omega is None for r in live if not r.accepted)
    with open_recording(path) as rec:
        assert rec.metadata["schema"] == "angvel.features.v2/8"
        assert [r["omega"] for r in rec.results if r["accepted"]] == [r.omega for r in accepted]
        assert all(r["omega_std"] == 7.0 and r["R"] == 400.0 for r in rec.results if r["accepted"])
        offline = [r.to_json(rec.fs) for r in analyze_recording(rec, predictor=LinearPredictor())]
    assert same([without_latency(r.to_json(session.fs)) for r in live], [without_latency(r) for r in offline])
    omegas = np.array([r.omega for r in accepted])
    ci = student_t_interval(omegas)
    lo, hi = stats.t.interval(0.95, omegas.size - 1, loc=omegas.mean(), scale=stats.sem(omegas))
    assert ci.n == omegas.size and math.isclose(ci.low, lo, rel_tol=1e-12) and math.isclose(ci.high, hi, rel_tol=1e-12)


class BrokenPredictor:
    def predict(self, features, **_):
        raise RuntimeError("model file is corrupt")


def test_a_failing_predictor_does_not_stop_the_run(pool, paper_detector_settings):
    session = live_session(
        bench(12), executor=pool, detector=paper_detector_settings, predictor=BrokenPredictor(),
        max_samples=200_000, throttle_hz=400_000.0,
    )
    live = run(session)
    p = session.status()["processing"]
    assert session.failed is None and p["predict_errors"] > 0
    flagged = [r for r in live if r.flags & FLAG_PREDICTOR_ERROR]
    assert flagged and all(r.omega is None for r in live)


def test_when_the_recorder_stops_processing_goes_on(tmp_path, pool, paper_detector_settings):
    """The free-space reserve trips (set above what any disk has): the recorder stops cleanly
    with its error in the status; the run goes on to the end."""
    path = tmp_path / "reserve.h5"
    session = live_session(
        bench(13), record=RecordingSettings(path=path, flush_interval_s=0.2, min_free_bytes=1 << 62),
        executor=pool, detector=paper_detector_settings, max_samples=300_000, throttle_hz=300_000.0,
    )
    live = run(session)
    st = session.status()
    assert session.failed is None and session.state is RunState.STOPPED
    assert st["recorder"]["state"] == "failed" and "disk almost full" in st["recorder"]["error"]
    assert "disk almost full" in st["last_error"]
    assert st["daq"]["samples"] == 300_000 and len(live) == st["processing"]["bursts"] >= 30
    with open_recording(path) as rec:  # closed cleanly, with the reason
        assert not rec.complete and rec.progress["state"] == "failed" and "disk almost full" in rec.progress["error"]
        assert len(rec.signal) < 300_000 and len(rec.results) < len(live)


def test_the_run_survives_a_daq_disconnect(pool, paper_detector_settings):
    session = live_session(
        bench(14, faults=FaultPlan(disconnect_after=30, reconnect_after_s=0.2)), executor=pool,
        detector=paper_detector_settings, max_samples=200_000, throttle_hz=400_000.0,
    )
    run(session)
    st = session.status()
    assert session.failed is None and st["daq"]["reconnects"] == 1 and st["daq"]["samples"] == 200_000
    assert session.truth is None  # two device sessions: the truth cannot be aligned by index


def test_a_stop_publishes_every_burst_even_with_fits_pending(pool, paper_detector_settings):
    session = live_session(
        bench(15, preset="accurate"), executor=pool, detector=paper_detector_settings,
        processing=ProcessingSettings(max_queued_bursts=512, max_pending=1024),
    )
    sub = session.subscribe("test", 1 << 14, FullPolicy.BLOCK)
    session.start()
    deadline = time.monotonic() + DEADLINE_S
    while session.status()["processing"]["queued_fits"] < 20 and time.monotonic() < deadline:
        session.wait(0.05)
    t0 = time.monotonic()
    in_time = session.stop(1.0)
    took = time.monotonic() - t0
    live = [m for m in sub.drain() if isinstance(m, LiveResult)]
    p = session.status()["processing"]
    assert in_time and took < 10.0
    assert p["published"] == p["bursts"] == len(live) and p["skipped_stopped"] > 0
    assert [r.sequence for r in live] == list(range(len(live)))


def test_recordings_rotate_by_age_into_contiguous_parts(tmp_path, pool, paper_detector_settings):
    n = 500_000
    session = live_session(
        bench(16), record=RecordingSettings(directory=tmp_path, prefix="rot", rotate_s=0.3, flush_interval_s=0.1),
        executor=pool, detector=paper_detector_settings, max_samples=n, throttle_hz=400_000.0,
    )
    live = run(session)
    files = sorted(tmp_path.glob("rot_*_p*.h5"))
    assert len(files) >= 3 and [str(f) for f in files] == session.status()["recorder"]["files"]
    position, raws, results = 0, [], []
    for k, f in enumerate(files):
        with open_recording(f) as rec:
            assert rec.complete and rec.metadata["part"] == k and rec.first_index == position
            assert rec.metadata["run_id"] == session.meta.run_id
            raws.append(rec.signal[:])
            results += rec.results
            position += len(rec.signal)
            if k == 1:  # a later part re-analyzed on its own: run indices, inside the part
                off = list(analyze_recording(rec))
                assert off and all(rec.first_index <= r.burst.start < position for r in off)
    assert position == n
    assert np.array_equal(np.concatenate(raws).astype(np.float32), device_stream(16, n))
    assert [r["sequence"] for r in results] == [r.sequence for r in live]


def test_measure_runs_on_the_virtual_bench(tmp_path):
    """The Quick start line: ``angvel measure`` on the virtual bench of a fresh install."""
    path = tmp_path / "m.h5"
    proc = subprocess.run(
        [sys.executable, "-m", "angvel.instrument.acquire.commands", "measure", "--duration", "3", "--record", str(path)],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = proc.stdout
    assert re.search(r"^measured .* on virtual bench \(sim-serial\)", out, re.M)
    assert re.search(r"^bursts \d+ .*accepted \d+", out, re.M)
    m = re.search(r"truth \(simulated flow\): (\d+) transits in the run, detected (\d+)", out)
    assert m and int(m.group(1)) >= 20 and int(m.group(2)) >= 0.9 * int(m.group(1))
    assert "complete" in out and "bursts" in proc.stderr  # the live line
    with open_recording(path) as rec:
        assert rec.complete and len(rec.signal) >= 250_000


@pytest.mark.slow
def test_measure_warns_once_when_the_run_does_not_look_like_the_models_scene(tmp_path):
    """A DAQ whose flow is three times noisier than the model's scene (σ = 6 through the
    exact-paper-scene model ``paper-ideal``, the failure that gave confident estimates 51 % off): ``angvel measure``
    warns once, clearly, and flags the run's estimates; the status carries the warning."""
    text = (Path(__file__).resolve().parents[1] / "instrument" / "sim" / "scenes" / "paper.toml").read_text()
    noisy = tmp_path / "noisy.toml"
    noisy.write_text(text.replace("noise_std = 2.0", "noise_std = 6.0").replace('name = "paper"', 'name = "noisy"'))
    rig = tmp_path / "rig.toml"
    rig.write_text(
        '[rig]\nname = "noisy bench"\n[daq]\ndriver = "sim-serial"\nrate_hz = 100000.0\n'
        f'[daq.options]\nscene = "{noisy}"\nseed = 3\npaced = true\n'
        '[analysis]\nscene = "paper"\npreset = "fast"\nmodel = "paper-ideal"\n'
    )
    proc = subprocess.run(
        [sys.executable, "-m", "angvel.instrument.acquire.commands", "measure", "--rig", str(rig), "--duration", "6"],
        cwd=tmp_path, capture_output=True, text=True, timeout=180,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    warned = [ln for ln in proc.stderr.splitlines() if "does not look like the scene" in ln]
    assert len(warned) == 1, proc.stderr
    assert "noise σ" in warned[0] and "train a model for this scene" in warned[0]
    assert "warning: this run does not look like the scene" in proc.stdout
