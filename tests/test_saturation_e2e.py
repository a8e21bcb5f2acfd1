"""Saturation end to end (issue 11, "Honest uncertainty"): a bright flow whose bursts peak at
about twice the DAQ's ±10 V input range, streamed by the simulated serial DAQ over its pty as
16-bit ADC codes (which end at the range), through the live path ``angvel measure`` runs: every
clipped burst is rejected as saturated and none of them gives an estimate, the bursts inside
the range go through, and the recording, analyzed offline with ``angvel analyze``, gives the
same verdicts (it carries the DAQ's range)."""

from __future__ import annotations

import io
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from angvel.instrument.acquire.bus import FullPolicy
from angvel.drivers.compose import build_rig
from angvel.instrument.acquire.measure import TruthIndex, run_measure
from angvel.instrument.acquire.recorder import RecordingSettings
from angvel.instrument.acquire.recording import open_recording
from angvel.instrument.acquire.results import LiveResult
from angvel.instrument.acquire.rig import virtual_bench
from angvel.instrument.acquire.session import LiveSession
from angvel.instrument.acquire.worker import ProcessingSettings
from angvel.instrument.cli import main as angvel
from angvel.instrument.signal.detector import REASON_SATURATED, SATURATION_MARGIN

ROOT = Path(__file__).resolve().parents[1]
DEADLINE_S = 120.0  # generous: a loaded 2-core machine
RANGE_V = 10.0  # the simulated DAQ's power-up range, ±V
#: V per unit of the paper scene's collected power: its burst peaks (~260–1100) become ~5–22 V,
#: median ~19 V — about twice the range, a few bursts below it.
GAIN = 0.02
N_SAMPLES = 1_500_000  # 15 s of signal at 100 kS/s: ~300 transits


pytestmark = pytest.mark.usefixtures("no_leaked_threads_or_processes")


def bright_scene(tmp_path: Path) -> Path:
    """The paper scene with a detector gain of GAIN V per unit (its noise scaled alike, so
    the bursts' SNR is the paper's): the flow a bright probe gives on a ±10 V DAQ."""
    text = (ROOT / "instrument" / "sim" / "scenes" / "paper.toml").read_text()
    for old, new in (("gain = 1.0", f"gain = {GAIN!r}"), ("noise_std = 2.0", f"noise_std = {2.0 * GAIN!r}"),
                     ('name = "paper"', 'name = "bright"')):
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "bright.toml"
    path.write_text(text)
    return path


def verdict(rec: dict) -> tuple:
    """What the live path and the offline analysis must agree on for one burst."""
    return (rec["sequence"], rec["start"], rec["stop"], rec["status"], rec["reason"], rec["omega"] is not None,
            tuple(rec["flags"]))


def test_a_bright_flow_through_a_16_bit_daq_is_rejected_as_saturated_live_and_offline(tmp_path, pool):
    rig = virtual_bench(seed=11, paced=False, frame_samples=1024, preset="fast", model="default")
    rig = replace(rig, daq=replace(rig.daq, range_v=RANGE_V,
                                   options={**rig.daq.options, "scene": str(bright_scene(tmp_path)),
                                            "sample_format": "i16"}))
    path = tmp_path / "bright.h5"
    session = LiveSession(
        rig, driver=build_rig(rig).daq, record=RecordingSettings(path=path, flush_interval_s=0.5), executor=pool,
        max_samples=N_SAMPLES,
        throttle_hz=400_000.0, processing=ProcessingSettings(max_queued_bursts=4096, max_pending=8192),
    )
    sub = session.subscribe("test", 1 << 14, FullPolicy.BLOCK)
    out, err = io.StringIO(), io.StringIO()
    summary = run_measure(rig, DEADLINE_S, session=session, out=out, err=err, handle_signals=False)
    assert summary.exit_status == 0, out.getvalue() + err.getvalue()
    assert summary.samples == N_SAMPLES and summary.lost_samples == 0 and summary.skipped_overload == 0
    live = [m for m in sub.drain() if isinstance(m, LiveResult)]
    assert len(live) == summary.bursts and len(live) >= 150

    # the DAQ sent ADC codes, which end at its range: the live detector knew the range
    assert session.meta.daq["float32_samples"] is False and session.meta.daq["range_v"] == RANGE_V
    assert session.meta.detector["saturation_v"] == RANGE_V

    with open_recording(path) as rec:
        assert rec.complete and len(rec.signal) == N_SAMPLES
        assert rec.config["daq"]["range_v"] == RANGE_V and rec.config["daq"]["float32_samples"] is False
        raw = rec.signal.read(0, N_SAMPLES)
        recorded = rec.results
    at_range = np.abs(raw) >= RANGE_V * (1 - SATURATION_MARGIN)
    top = float(np.max(np.abs(raw)))
    assert RANGE_V * (1 - 1e-4) <= top <= RANGE_V  # the int16 end code, 10 V · 32767/32768
    clipped_bursts = {r.sequence for r in live if at_range[r.burst.start:r.burst.stop].any()}

    # every burst with a sample at the range's end is rejected as saturated, never estimated
    saturated = [r for r in live if r.reason == REASON_SATURATED]
    assert {r.sequence for r in saturated} == clipped_bursts
    assert len(saturated) >= 100
    assert all(r.status.value == "rejected" and not r.has_omega and r.analysis.features is None for r in saturated)
    assert summary.reasons.get(REASON_SATURATED) == len(saturated)
    assert summary.to_json()["reasons"][REASON_SATURATED] == len(saturated)
    assert f"{REASON_SATURATED}: {len(saturated)}" in out.getvalue()

    # against the flow's truth (independent of the detector): a transit whose clean peak is
    # clearly above the range gives only saturated, unestimated bursts; one clearly below
    # gives bursts that are never called saturated, and they are estimated
    truth = [t for t in session.truth if t.start >= 0 and t.stop <= N_SAMPLES]
    index = TruthIndex(truth)
    on: dict[int, list[LiveResult]] = {}
    for r in live:
        for k in index.hits(r.burst.core_start, r.burst.core_stop):
            on.setdefault(k, []).append(r)
    bright = [k for k, t in enumerate(index.ordered) if t.peak * GAIN >= 1.1 * RANGE_V and k in on]
    dim = [k for k, t in enumerate(index.ordered) if t.peak * GAIN <= 0.8 * RANGE_V and k in on]
    assert len(bright) >= 100 and len(dim) >= 3, (len(bright), len(dim))
    for k in bright:
        assert not any(r.has_omega for r in on[k])
        assert any(r.reason == REASON_SATURATED for r in on[k])
    dim_results = [r for k in dim for r in on[k]]
    assert not [r for r in dim_results if r.reason == REASON_SATURATED]
    assert sum(r.has_omega for r in dim_results) >= 0.7 * len(dim_results)
    # no clipped burst gave an unflagged estimate (none gave any)
    assert not [r for r in live if r.sequence in clipped_bursts and r.has_omega and not r.flags]

    # the recording and its offline analysis (the recorded range) give the same verdicts
    live_json = [r.to_json(session.fs) for r in live]
    assert [verdict(r) for r in recorded] == [verdict(r) for r in live_json]
    # with the recorded detector settings, and with the detector tuned afresh to a scene given
    # on the command line (then the range comes from the recorded daq.range_v alone)
    for extra in ([], ["--scene", "paper"]):
        offline = tmp_path / "offline.jsonl"
        assert angvel(["analyze", str(path), "--out", str(offline), "--quiet", *extra]) == 0
        lines = [json.loads(line) for line in offline.read_text().splitlines()]
        assert [verdict(r) for r in lines] == [verdict(r) for r in live_json], extra
        assert sum(r["reason"] == REASON_SATURATED for r in lines) == len(saturated)
