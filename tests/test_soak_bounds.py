"""What grows with a run stays bounded (issue 13's soak): the running statistics, the latency
histogram and window, the reason counters, the streaming truth scorer and the measure tally
hold a fixed amount however many results go through them, and give the same numbers as a
direct computation over everything."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from angvel.instrument.acquire.measure import (
    RECENT,
    ResultDigest,
    RunTally,
    TruthScorer,
    moments_interval,
    score_against_truth,
    student_t_interval,
)
from angvel.instrument.acquire.results import flag_names
from angvel.instrument.acquire.running import LogHistogram, RecentWindow, RunningMoments
from angvel.instrument.acquire.worker import LATENCY_WINDOW, MAX_REASONS, REASON_OTHER, ProcessingStats
from angvel.instrument.errors import ParameterError
from angvel.instrument.sim.stream import TransitTruth


def test_running_moments_match_numpy() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(300.0, 40.0, 200_000)
    m = RunningMoments()
    m.extend(x)
    m.add(math.nan)
    assert m.n == x.size and m.skipped == 1
    assert m.mean == pytest.approx(x.mean(), rel=1e-12)
    assert m.std == pytest.approx(x.std(ddof=1), rel=1e-9)
    assert m.rms == pytest.approx(np.sqrt(np.mean(x * x)), rel=1e-12)
    ci, direct = moments_interval(m), student_t_interval(x)
    assert (ci.n, ci.low, ci.high) == (direct.n, pytest.approx(direct.low), pytest.approx(direct.high))


def test_log_histogram_quantiles_within_its_accuracy_in_fixed_memory() -> None:
    rng = np.random.default_rng(2)
    h = LogHistogram(1e-5, 1e3, ratio=1.01)
    bins = h.counts.size
    x = rng.lognormal(math.log(0.045), 0.6, 300_000)
    for v in x:
        h.add(v)
    assert h.counts.size == bins and h.n == x.size and int(h.counts.sum()) == x.size
    xs = np.sort(x)
    for q in (0.01, 0.5, 0.9, 0.99, 0.999):
        exact = xs[int(round(q * (x.size - 1)))]
        assert abs(h.quantile(q) / exact - 1) <= h.relative_accuracy + 1e-12, q
    assert h.relative_accuracy == pytest.approx(0.005, abs=1e-4)


def test_log_histogram_out_of_range_and_bad_input() -> None:
    h = LogHistogram(1e-3, 1.0)
    assert h.quantile(0.5) is None
    for v in (0.0, 1e-6, 5.0, 0.1, math.nan):
        h.add(v)
    assert (h.n, h.underflow, h.overflow) == (4, 2, 1)
    assert h.quantile(0.0) == 1e-3 and h.quantile(1.0) == 1.0
    with pytest.raises(ParameterError):
        LogHistogram(1.0, 0.5)
    with pytest.raises(ParameterError):
        LogHistogram(1e-3, 1.0, ratio=1.0)
    with pytest.raises(ParameterError):
        h.quantile(1.5)


def test_recent_window_keeps_the_last_values_exactly() -> None:
    w = RecentWindow(100)
    x = np.arange(10_000, dtype=float) ** 1.5
    for v in x:
        w.add(v)
    assert len(w) == 100 and w.added == x.size
    np.testing.assert_array_equal(w.values(), x[-100:])
    assert w.percentiles((50.0, 99.0)) == tuple(np.percentile(x[-100:], (50.0, 99.0)))
    with pytest.raises(ParameterError):
        RecentWindow(0)


def test_latency_stats_stay_bounded_and_correct() -> None:
    rng = np.random.default_rng(3)
    st = ProcessingStats()
    n = 20 * LATENCY_WINDOW
    lat = rng.gamma(3.0, 0.015, n)
    for v in lat:
        st.latency.add(float(v))
    assert len(st.latency.recent) == LATENCY_WINDOW
    assert st.latency.run.n == n
    p50, p99 = st.latency_percentiles()
    xs = np.sort(lat)
    for got, q in ((p50, 0.5), (p99, 0.99)):
        assert abs(got / xs[int(round(q * (n - 1)))] - 1) <= 0.005 + 1e-12
    assert st.recent_latency_percentiles() == tuple(np.percentile(lat[-LATENCY_WINDOW:], (50.0, 99.0)))
    assert ProcessingStats().latency_percentiles() is None and ProcessingStats().recent_latency_percentiles() is None


def test_reason_counter_is_bounded_and_counts_everything() -> None:
    st = ProcessingStats()
    for k in range(10 * MAX_REASONS):
        st.count_reason("no convergence")
        st.count_reason(f"non-finite features (value {k})")
    assert len(st.reasons) == MAX_REASONS + 1  # the first MAX_REASONS reasons, then "other"
    assert sum(st.reasons.values()) == 20 * MAX_REASONS
    assert st.reasons["no convergence"] == 10 * MAX_REASONS
    assert st.reasons[REASON_OTHER] == 10 * MAX_REASONS - (MAX_REASONS - 1)


def _flow(n: int, rng: np.random.Generator) -> list[TransitTruth]:
    """Non-overlapping transits, the first starting before the run (negative start)."""
    out, pos = [], -300
    for k in range(n):
        length = int(rng.integers(200, 900))
        omega = float(rng.uniform(300, 1040))
        out.append(TransitTruth(k, pos, pos + length, omega, 400.0, 340.0, 0.5, "ccw", 1.0, False))
        pos += length + int(rng.integers(5, 600))
    return out


def _bursts(truth: list[TransitTruth], rng: np.random.Generator) -> list[ResultDigest]:
    """Burst cores in increasing order: most on one transit, some split in two, some missed,
    some merging two transits, some spurious (in the gaps), with and without Ω and flags."""
    out: list[ResultDigest] = []

    def burst(a: int, b: int, omega_true: float | None) -> None:
        kind = rng.random()
        if kind < 0.1:
            out.append(ResultDigest(a, b, "rejected", "no convergence", None))
        elif kind < 0.15:
            out.append(ResultDigest(a, b, "skipped", "skipped: overload", None))
        else:
            om = (omega_true or 500.0) * (1 + rng.normal(0, 0.05))
            std = float("nan") if 0.85 < kind < 0.86 else abs(om) * 0.04
            out.append(ResultDigest(a, b, "accepted", "", om, std, int(kind > 0.9) | (2 if kind > 0.95 else 0)))

    k = 0
    while k < len(truth):
        t = truth[k]
        u = rng.random()
        if u < 0.05:  # missed
            k += 1
        elif u < 0.1 and k + 1 < len(truth):  # merged: one core over two transits
            burst(t.start + 10, truth[k + 1].start + 10, None)
            k += 2
            continue
        elif u < 0.15:  # split
            mid = (t.start + t.stop) // 2
            burst(t.start + 5, mid, t.omega)
            burst(mid, t.stop - 5, t.omega)
            k += 1
        else:
            burst(t.start + 20, t.stop - 20, t.omega)
            k += 1
        if k < len(truth) and truth[k].start - t.stop > 50 and rng.random() < 0.05:  # spurious, in the gap
            burst(t.stop + 10, t.stop + 30, None)
    return out


def test_streaming_truth_scorer_equals_batch_scoring_in_bounded_memory() -> None:
    rng = np.random.default_rng(4)
    truth = _flow(20_000, rng)
    results = _bursts(truth, rng)
    n_samples = (truth[-1].start + truth[-1].stop) // 2  # the last transit runs past the end
    batch = score_against_truth(results, truth, n_samples)
    scorer = TruthScorer()
    held = 0
    t_next = 0
    for r in results:  # transits arrive a little ahead of the bursts, as from the device
        while t_next < len(truth) and truth[t_next].start < r.core_stop + 5000:
            scorer.add_transits([truth[t_next]])
            t_next += 1
        scorer.add(r)
        held = max(held, scorer.held)
    scorer.add_transits(truth[t_next:])
    got = scorer.finish(n_samples)
    for name in ("transits", "detected", "missed", "split", "merged", "spurious"):
        assert getattr(got, name) == getattr(batch, name), name
    assert batch.split > 0 and batch.merged > 0 and batch.spurious > 0 and batch.missed > 0
    assert held <= 20  # the transits within 5000 samples of the latest burst, not the run
    assert got.matches == []
    e = np.array([m[0] - m[2] for m in batch.unflagged()])
    te = got.error
    assert te.n == e.size == batch.error.n and te.n_matches == len(batch.matches)
    assert te.error.mean == pytest.approx(e.mean(), rel=1e-9)
    assert te.error.rms == pytest.approx(np.sqrt(np.mean(e * e)), rel=1e-9)
    true = np.array([m[2] for m in batch.unflagged()])
    rel = np.sort(np.abs(e) / true)
    assert abs(te.relative.quantile(0.5) / rel[int(round(0.5 * (rel.size - 1)))] - 1) <= 0.005 + 1e-12
    std = np.array([m[1] for m in batch.unflagged()])
    assert te.within == int(np.sum(np.abs(e) <= std))
    assert not te.std_finite  # a NaN σ_Ω among the unflagged matches turns coverage off


def test_run_tally_is_bounded_and_matches_a_direct_computation() -> None:
    rng = np.random.default_rng(5)
    truth = _flow(5000, rng)
    results = _bursts(truth, rng)
    tally = RunTally.of(results, truth)
    assert len(tally.recent) == RECENT
    assert tally.bursts == len(results)
    assert tally.accepted == sum(r.accepted for r in results)
    assert tally.rejected == sum(r.status == "rejected" for r in results)
    unflagged = np.array([r.omega for r in results if r.accepted and r.omega is not None and not r.flags])
    direct = student_t_interval(unflagged)
    ci = moments_interval(tally.omega)
    assert ci.n == direct.n and ci.mean == pytest.approx(direct.mean) and ci.high == pytest.approx(direct.high)
    assert tally.flagged == sum(1 for r in results if r.accepted and r.omega is not None and r.flags)
    # each flag counted once per flagged estimate that carries it
    flagged = [r for r in results if r.accepted and r.omega is not None and r.flags]
    want = Counter(name for r in flagged for name in flag_names(r.flags))
    assert tally.flag_counts == want and len(want) == 2 and sum(want.values()) > tally.flagged > 0
    last = [r for r in results if r.accepted and r.omega is not None][-RECENT:]
    assert [r for r, _ in tally.recent] == last
    index = {t.start: t for t in truth}
    for r, true in tally.recent:
        hits = [t for t in index.values() if t.start < r.core_stop and t.stop > r.core_start]
        assert true == (hits[0].omega if len(hits) == 1 else None)
    assert RunTally.of(results, None).scorer is None


def test_endless_flow_keeps_only_its_latest_truth(monkeypatch: pytest.MonkeyPatch) -> None:
    from angvel.instrument.sim import stream
    from angvel.instrument.sim.scene import load_scene

    scene = load_scene("paper")
    full = stream.FlowStream(scene, np.random.default_rng(7), rate_hz=200.0)
    full.read(int(scene.fs))  # 1 s: ~100 transits, all kept (ENDLESS_TRUTH_KEPT is larger)
    assert full.truth_dropped == 0 and len(full.truth) > 40
    monkeypatch.setattr(stream, "ENDLESS_TRUTH_KEPT", 16)
    bounded = stream.FlowStream(scene, np.random.default_rng(7), rate_hz=200.0)
    for _ in range(10):
        bounded.read(int(scene.fs) // 10)
        assert len(bounded.truth) <= 16
    assert bounded.truth_dropped + len(bounded.truth) == len(full.truth)
    assert bounded.truth == full.truth[bounded.truth_dropped:]  # same transits, same indices
    finite = stream.FlowStream(scene, np.random.default_rng(7), n_transits=40, rate_hz=200.0)
    finite.read(int(scene.fs))
    assert len(finite.truth) == 40 and finite.truth_dropped == 0


def test_session_truth_since_follows_a_bounded_flow() -> None:
    from types import SimpleNamespace

    from angvel.drivers.compose import build_rig
    from angvel.instrument.acquire.rig import virtual_bench
    from angvel.instrument.acquire.session import LiveSession

    flow = SimpleNamespace(truth=[])
    core = SimpleNamespace(sessions=[SimpleNamespace(flow=0, world_start=100)], flows=[flow])
    rig = virtual_bench()
    session = LiveSession(rig, driver=build_rig(rig).daq)  # never started: the DAQ stays closed
    session._sim_device = SimpleNamespace(core=core)
    seen: list[TransitTruth] = []
    k = 0
    for step in range(50):
        for j in range(7):  # the device schedules 7 transits, then drops old ones
            i = 7 * step + j
            flow.truth.append(TransitTruth(i, 1000 * i, 1000 * i + 500, 500.0, 1, 1, 0, "ccw", 1, False))
        del flow.truth[: max(0, len(flow.truth) - 20)]
        new, k = session.truth_since(k)
        seen.extend(new)
    assert [t.index for t in seen] == list(range(350))
    assert seen[3].start == 3000 - 100  # in run sample indices
    assert session.truth_since(k) == ([], k)
