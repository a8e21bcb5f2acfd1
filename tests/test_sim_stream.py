"""The stream generator and the training-range sampler."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from angvel.instrument.errors import SceneError
from angvel.instrument.sim.sampler import R_bounds, sample_orbits
from angvel.instrument.sim.simulator import Simulator
from angvel.instrument.sim.stream import FlowStream, read_truth_csv, write_truth_csv


def test_sampler_respects_the_training_ranges(paper_scene):
    orbits = sample_orbits(paper_scene, 20_000, np.random.default_rng(0))
    t = paper_scene.training
    assert np.all((orbits.D >= t.D[0]) & (orbits.D <= t.D[1]))
    assert np.all((orbits.phi >= t.phi[0]) & (orbits.phi <= t.phi[1]))
    assert np.all((orbits.omega >= t.omega[0]) & (orbits.omega <= t.omega[1]))
    lo, hi = R_bounds(paper_scene, orbits.D)
    assert np.all((orbits.R >= lo) & (orbits.R <= hi))
    assert np.all((orbits.R >= t.R[0]) & (orbits.R <= t.R[1]))
    reach = paper_scene.beam.petal_radius + paper_scene.particle.radius
    assert reach == pytest.approx(93.84 * np.sqrt(2.5) + 20)
    assert np.all(np.abs(orbits.R - orbits.D) < reach)
    # uniform in area on the annulus: half the centres lie inside the mid-area radius
    mid = np.sqrt((t.D[0] ** 2 + t.D[1] ** 2) / 2)
    assert np.mean(orbits.D < mid) == pytest.approx(0.5, abs=0.015)


def test_sampler_directions(paper_scene):
    from dataclasses import replace

    both = replace(paper_scene, training=replace(paper_scene.training, direction="both"))
    om = sample_orbits(both, 10_000, np.random.default_rng(1)).omega
    assert np.mean(om > 0) == pytest.approx(0.5, abs=0.03)
    cw = replace(paper_scene, training=replace(paper_scene.training, direction="cw"))
    assert np.all(sample_orbits(cw, 100, np.random.default_rng(1)).omega < 0)


def test_sampler_refuses_ranges_without_orbits(paper_scene):
    from dataclasses import replace

    bad = replace(paper_scene, training=replace(paper_scene.training, R=(1.0, 2.0)))
    with pytest.raises(SceneError, match="admit"):
        sample_orbits(bad, 10, np.random.default_rng(0))


def test_stream_truth_and_signal_agree(quiet_paper_scene):
    stream = FlowStream(quiet_paper_scene, np.random.default_rng(7), n_transits=40)
    sig = stream.read_to_end()
    assert stream.finished and sig.size == stream.end
    truth = stream.truth
    assert len(truth) == 40
    sim = Simulator(quiet_paper_scene)
    covered = np.zeros(sig.size, bool)
    for k, tr in enumerate(truth):
        assert 0 < tr.start < tr.stop <= sig.size
        if k:
            gap = tr.start - truth[k - 1].stop
            assert gap >= round(stream.min_gap_s * quiet_paper_scene.fs)
        from angvel.instrument.sim.trajectory import ArcTrajectory

        ref = sim.transit(ArcTrajectory(R=tr.R, D=tr.D, phi=tr.phi, omega=tr.omega), noise=False)
        np.testing.assert_array_equal(sig[tr.start : tr.stop], ref.signal)
        assert tr.peak == pytest.approx(ref.peak)
        covered[tr.start : tr.stop] = True
    assert np.all(sig[~covered] == 0.0)  # noise-free: nothing between transits


def test_stream_gaps_follow_the_shifted_poisson_law(quiet_paper_scene):
    stream = FlowStream(quiet_paper_scene, np.random.default_rng(8), n_transits=400, rate_hz=50.0)
    stream.read_to_end()
    starts = np.array([t.start for t in stream.truth[1:]])
    stops = np.array([t.stop for t in stream.truth[:-1]])
    gaps = (starts - stops) / quiet_paper_scene.fs
    assert gaps.min() >= stream.min_gap_s - 1 / quiet_paper_scene.fs
    assert gaps.mean() == pytest.approx(stream.min_gap_s + 1 / 50.0, rel=0.15)
    assert stream.min_gap_s == pytest.approx(0.5 * stream.mean_transit_s)


@settings(max_examples=15, deadline=None)
@given(st.lists(st.integers(min_value=0, max_value=20_000), min_size=1, max_size=40))
def test_stream_does_not_depend_on_block_sizes(paper_scene, sizes):
    ref_stream = FlowStream(paper_scene, np.random.default_rng(123), n_transits=6)
    ref = ref_stream.read_to_end()
    stream = FlowStream(paper_scene, np.random.default_rng(123), n_transits=6)
    parts = [stream.read(n) for n in sizes]
    while not stream.finished:
        parts.append(stream.read(5000))
    got = np.concatenate(parts)[: ref.size]
    np.testing.assert_array_equal(got, ref)
    assert stream.truth == ref_stream.truth


def test_endless_stream_keeps_scheduling(paper_scene):
    stream = FlowStream(paper_scene, np.random.default_rng(2), rate_hz=200.0)
    for _ in range(20):
        block = stream.read(10_000)
        assert block.size == 10_000 and np.all(np.isfinite(block))
    assert len(stream.truth) > 5 and stream.end is None
    with pytest.raises(Exception):
        stream.read_to_end()


def test_truth_csv_round_trip(tmp_path, quiet_paper_scene):
    stream = FlowStream(quiet_paper_scene, np.random.default_rng(4), n_transits=5)
    stream.read_to_end()
    write_truth_csv(stream.truth, tmp_path / "t.csv")
    assert read_truth_csv(tmp_path / "t.csv") == stream.truth
