"""Numerical stability of the simulator at the extremes of every parameter range:
finite output or a clear error, never NaN, never a hang."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from angvel.instrument.errors import TrajectoryError
from angvel.instrument.sim.beams import PetalBeam, RingBeam
from angvel.instrument.sim.grid import Grid
from angvel.instrument.sim.particle import Particle
from angvel.instrument.sim.simulator import Simulator
from angvel.instrument.sim.trajectory import ArcTrajectory


def assert_finite_transit(tr):
    assert tr.n_samples >= 1
    assert np.all(np.isfinite(tr.signal))
    assert np.all(np.isfinite(tr.power))
    assert np.all(tr.power >= 0)


@pytest.mark.parametrize("omega", [1.0, -1.0, 1e4, -1e4])
def test_omega_extremes(paper_sim, omega):
    tr = paper_sim.transit(ArcTrajectory(R=400, D=340.3, phi=-0.178, omega=omega), noise=False)
    assert_finite_transit(tr)
    # the same path at any speed: duration scales as 1/|Ω|
    assert tr.duration == pytest.approx(7.331e-3 * 250 / abs(omega), rel=1e-3)
    assert not tr.empty


@pytest.mark.parametrize("l", [1, -1, 20, -20])
def test_l_extremes(quiet_paper_scene, l):
    sim = Simulator(replace(quiet_paper_scene, beam=PetalBeam(l=l, w0=93.84)))
    tr = sim.transit(ArcTrajectory(R=300, D=250, phi=0.5, omega=300), noise=False)
    assert_finite_transit(tr)
    assert not tr.empty


def test_l_20_with_large_radial_order_stays_finite():
    beam = RingBeam(l=20, p=6, w0=30.0)
    x = np.linspace(-2000, 2000, 4001)
    I = beam.intensity(x, np.zeros_like(x))
    assert np.all(np.isfinite(I)) and I.max() <= 1.0 + 1e-12


@pytest.mark.parametrize("w0", [2.0, 3.0, 5000.0])
def test_waist_of_a_few_pixels_and_larger_than_the_grid(quiet_paper_scene, w0):
    sim = Simulator(replace(quiet_paper_scene, beam=PetalBeam(l=4, w0=w0)))
    tr = sim.transit(ArcTrajectory(R=100, D=80, phi=0.3, omega=500), noise=False)
    assert_finite_transit(tr)
    assert sim.field.peak <= math.pi * 20**2 * (1 + 1e-3)


@pytest.mark.parametrize("radius", [0.2, 0.9])
def test_particle_smaller_than_a_pixel(quiet_paper_scene, radius):
    sim = Simulator(replace(quiet_paper_scene, particle=Particle(radius)))
    tr = sim.transit(ArcTrajectory(R=400, D=340.3, phi=-0.178, omega=250), noise=False)
    assert_finite_transit(tr)
    # a sub-pixel disc collects ≈ πr² × the local intensity
    assert sim.field.peak == pytest.approx(math.pi * radius**2, rel=0.02)


def test_particle_much_larger_than_the_beam(quiet_paper_scene):
    scene = replace(
        quiet_paper_scene, beam=PetalBeam(l=4, w0=10.0), particle=Particle(250.0),
        grid=Grid(width=301, height=241),
    )
    sim = Simulator(scene)
    tr = sim.transit(ArcTrajectory(R=60, D=40, phi=0.0, omega=200), noise=False)
    assert_finite_transit(tr)
    # the disc swallows the whole beam: the signal is flat at the beam's total power
    assert np.ptp(tr.signal[tr.n_samples // 3 : 2 * tr.n_samples // 3]) < 1e-6 * tr.peak


def test_grazing_orbit(paper_sim):
    extent = paper_sim.scene.beam.extent()
    # the orbit passes ~20 px outside the dark radius of the beam plus the particle radius
    tr = paper_sim.transit(ArcTrajectory(R=100, D=extent + 100 - 40, phi=0.0, omega=300), noise=False)
    assert_finite_transit(tr)
    assert tr.peak > 0


def test_orbit_on_grid_but_never_lit_is_empty_and_says_so(quiet_paper_scene):
    scene = replace(quiet_paper_scene, beam=PetalBeam(l=4, w0=20.0))
    sim = Simulator(scene)
    tr = sim.transit(ArcTrajectory(R=40, D=420, phi=0.45, omega=300), noise=False)
    assert tr.empty
    assert "never reaches the lit beam" in tr.reason
    assert np.all(np.isfinite(tr.signal))


def test_orbit_that_never_touches_the_grid_raises(paper_sim):
    with pytest.raises(TrajectoryError, match="never crosses the grid"):
        paper_sim.transit(ArcTrajectory(R=100, D=5000, phi=0.0, omega=300), noise=False)


def test_orbit_enclosing_the_grid_raises(paper_sim):
    with pytest.raises(TrajectoryError):
        paper_sim.transit(ArcTrajectory(R=5000, D=10, phi=0.0, omega=300), noise=False)


@pytest.mark.parametrize("fs", [1e3, 1e4, 1e6, 1e7])
def test_sample_rate_extremes(quiet_paper_scene, fs):
    sim = Simulator(quiet_paper_scene.with_fs(fs))
    tr = sim.transit(ArcTrajectory(R=400, D=340.3, phi=-0.178, omega=250), noise=False)
    assert_finite_transit(tr)
    assert tr.n_samples == math.floor(tr.duration * fs * (1 + 1e-12)) + 1


def test_fast_orbit_at_low_rate_gives_few_samples(quiet_paper_scene):
    sim = Simulator(quiet_paper_scene.with_fs(1e3))
    tr = sim.transit(ArcTrajectory(R=400, D=340.3, phi=-0.178, omega=1e4), noise=False)
    assert tr.n_samples == 1
    assert_finite_transit(tr)


def test_too_many_samples_is_a_clear_error(quiet_paper_scene):
    sim = Simulator(quiet_paper_scene.with_fs(1e7))
    with pytest.raises(TrajectoryError, match="max_samples"):
        sim.transit(ArcTrajectory(R=400, D=340.3, phi=-0.178, omega=0.1), noise=False)


def test_concentric_full_orbit_starts_far_side_and_lasts_one_revolution(paper_sim):
    tr = paper_sim.transit(ArcTrajectory(R=200, D=30, phi=1.0, omega=-400), noise=False)
    assert tr.grid_pass.full_orbit
    assert tr.duration == pytest.approx(2 * math.pi / 400)
