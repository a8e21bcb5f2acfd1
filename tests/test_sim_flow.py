"""Flows as data (instrument/sim/flow.py): the flow kinds against their physics, the crossing
distribution, turbulence, the scene format and hash, and FlowStream's transits."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from angvel.instrument.errors import SceneError
from angvel.instrument.sim.flow import FlowField, Fluctuation, flow_from_table
from angvel.instrument.sim.sampler import probe_reach
from angvel.instrument.sim.scene import load_scene, scene_from_dict
from angvel.instrument.sim.stream import FlowStream

#: The paper scene's content hash before flows existed (a model card and recordings name it).
PAPER_HASH = "d06f20dd52594f8f14f487380a9a30198a4d2a98c385d415e168f4c3629d8acb"


@pytest.fixture(scope="module")
def paper():
    return load_scene("paper")


def with_flow(scene, **kw):
    return scene.with_flow(kw)


# --- the flow kinds -------------------------------------------------------------------------


def test_solid_body_is_one_omega_everywhere():
    f = FlowField("solid-body", 400.0)
    assert np.all(f.omega_at(np.array([1.0, 300.0, 5000.0])) == 400.0)
    assert f.probe_omega == 400.0


def test_free_vortex_is_alpha_over_r_squared_with_omega_at_d():
    f = FlowField("free-vortex", 400.0, axis_D=500.0)
    alpha = 400.0 * 500.0 ** 2
    R = np.array([100.0, 250.0, 500.0, 1000.0])
    np.testing.assert_allclose(f.omega_at(R), alpha / R ** 2, rtol=1e-15)
    assert f.probe_omega == pytest.approx(400.0, rel=1e-15)


def test_rankine_is_solid_inside_free_outside_and_continuous():
    f = FlowField("rankine", 400.0, core_radius=600.0)
    assert np.all(f.omega_at(np.array([1.0, 300.0, 600.0])) == 400.0)
    np.testing.assert_allclose(f.omega_at(np.array([1200.0])), [100.0], rtol=1e-15)
    just_out = f.omega_at(np.array([600.0 * (1 + 1e-9)]))[0]
    assert just_out == pytest.approx(400.0, rel=1e-8)
    assert f.probe_omega == 400.0  # the probe (D = 500) inside the core
    assert FlowField("rankine", 400.0, axis_D=1200.0, core_radius=600.0).probe_omega == pytest.approx(100.0)


@pytest.mark.parametrize("kw, key", [
    ({"kind": "vortex"}, "flow.kind"),
    ({"kind": "solid-body"}, "flow.omega"),
    ({"kind": "solid-body", "omega": 0.0}, "flow.omega"),
    ({"kind": "solid-body", "omega": -5.0}, "flow.omega"),
    ({"kind": "solid-body", "omega": math.inf}, "flow.omega"),
    ({"kind": "orbits", "omega": 400.0}, "flow.omega"),
    ({"kind": "solid-body", "omega": 400.0, "axis_D": -1.0}, "flow.axis_D"),
    ({"kind": "rankine", "omega": 400.0, "core_radius": 0.0}, "flow.core_radius"),
    ({"kind": "solid-body", "omega": 400.0, "turbulence": -0.1}, "flow.turbulence"),
    ({"kind": "solid-body", "omega": 400.0, "correlation_s": -1.0}, "flow.correlation_s"),
    ({"kind": "solid-body", "omega": 400.0, "direction": "up"}, "flow.direction"),
    ({"kind": "free-vortex", "omega": 400.0, "axis_D": 0.0}, "flow.axis_D"),
    ({"kind": "solid-body", "omega": 400.0, "spin": 1.0}, "flow.spin"),
    ({"kind": "solid-body", "omega": "fast"}, "flow.omega"),
])
def test_bad_flow_tables_name_the_key(kw, key):
    with pytest.raises(SceneError, match=key.replace(".", r"\.")):
        flow_from_table(kw)


# --- where particles cross the probe --------------------------------------------------------


@pytest.mark.parametrize("kind", ["solid-body", "free-vortex", "rankine"])
def test_radii_follow_the_flux_through_the_probe(kind):
    """R is drawn with density ∝ |Ω(R)|·R over |R − D| < r_p + r: the sample mean of R matches
    the quadrature of that density within 4 standard errors."""
    f = FlowField(kind, 400.0)
    reach = 168.4
    R = f.draw_radii(reach, 40_000, np.random.default_rng(3))
    lo, hi = f.crossing_band(reach)
    assert R.min() >= lo and R.max() <= hi
    grid = np.linspace(lo, hi, 20_001)
    w = f.omega_at(grid) * grid
    mean = np.trapezoid(w * grid, grid) / np.trapezoid(w, grid)
    assert abs(R.mean() - mean) < 4 * R.std() / math.sqrt(R.size)


def test_particle_mean_factor_against_its_closed_form():
    """Free vortex, density ∝ α/R over [lo, hi]: E[Ω] = α·½(lo⁻² − hi⁻²)/ln(hi/lo)."""
    reach = 168.4
    f = FlowField("free-vortex", 400.0, axis_D=500.0)
    lo, hi = f.crossing_band(reach)
    expected = 0.5 * (lo ** -2 - hi ** -2) / math.log(hi / lo) * 500.0 ** 2
    assert f.particle_mean_factor(reach) == pytest.approx(expected, rel=1e-6)
    assert FlowField("solid-body", 400.0).particle_mean_factor(reach) == pytest.approx(1.0, abs=1e-12)
    # a Rankine core holding the whole band is a solid body
    assert FlowField("rankine", 400.0, core_radius=1e4).particle_mean_factor(reach) == pytest.approx(1.0, abs=1e-12)


def test_axis_on_the_beam_axis_gives_concentric_orbits(paper):
    scene = with_flow(paper, kind="solid-body", omega=200.0, axis_D=0.0)
    s = FlowStream(scene, np.random.default_rng(1), n_transits=5)
    s.read_to_end()
    assert all(t.D == 0.0 and 0 < t.R <= probe_reach(scene) for t in s.truth)


def test_an_empty_band_is_refused():
    with pytest.raises(SceneError, match="reaches the probe"):
        FlowField("solid-body", 400.0, axis_D=0.0).crossing_band(0.0)


# --- turbulence ------------------------------------------------------------------------------


@pytest.mark.parametrize("intensity", [0.0, 0.05, 0.3, 1.0])
def test_turbulent_factor_has_mean_one_and_rms_near_intensity(intensity):
    fl = Fluctuation(FlowField("solid-body", 400.0, turbulence=intensity), np.random.default_rng(5))
    x = np.array([fl.factor(0.01 * k) for k in range(40_000)])
    assert np.all(x > 0)
    assert x.mean() == pytest.approx(1.0, abs=5 * max(x.std(), 1e-12) / math.sqrt(x.size) + 1e-12)
    assert np.log(x).std() == pytest.approx(intensity, rel=0.03, abs=1e-12)


def test_turbulence_correlation_time_across_successive_particles():
    def lag1(tau):
        fl = Fluctuation(FlowField("solid-body", 400.0, turbulence=0.1, correlation_s=tau), np.random.default_rng(9))
        z = np.log([fl.factor(0.01 * k) for k in range(20_000)])
        return np.corrcoef(z[:-1], z[1:])[0, 1]

    assert abs(lag1(0.0)) < 0.05
    # Δt = 10 ms, τ = 100 ms: ρ = e^−0.1
    assert lag1(0.1) == pytest.approx(math.exp(-0.1), abs=0.02)


# --- the scene: format, hash, streams -------------------------------------------------------


def test_the_paper_scene_hash_is_unchanged_and_a_flow_enters_it(paper):
    assert paper.content_hash() == PAPER_HASH
    solid = with_flow(paper, kind="solid-body", omega=400.0)
    other = with_flow(paper, kind="solid-body", omega=401.0)
    assert len({solid.content_hash(), other.content_hash(), PAPER_HASH}) == 3
    # the arrival rate is not physics of a burst
    assert with_flow(paper, kind="orbits", rate_hz=50.0).content_hash() == PAPER_HASH


def test_a_flow_round_trips_through_the_scene_file(paper):
    scene = with_flow(paper, kind="rankine", omega=300.0, axis_D=450.0, axis_phi=0.7, core_radius=550.0,
                      direction="cw", turbulence=0.05, correlation_s=0.2)
    again = scene_from_dict(scene.to_dict())
    assert again.flow == scene.flow
    assert again.content_hash() == scene.content_hash()


def test_unknown_flow_key_in_a_scene_file_is_named(paper):
    d = paper.to_dict()
    d["flow"]["vorticity"] = 1.0
    with pytest.raises(SceneError, match="vorticity"):
        scene_from_dict(d)


def test_independent_orbits_stream_exactly_as_before(paper):
    """A scene with ``kind = "orbits"`` written out draws the very same samples."""
    a = FlowStream(paper, np.random.default_rng(11), n_transits=6).read_to_end()
    b = FlowStream(with_flow(paper, kind="orbits"), np.random.default_rng(11), n_transits=6).read_to_end()
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("kind, direction", [("solid-body", "ccw"), ("free-vortex", "ccw"), ("rankine", "cw")])
def test_flow_stream_transits_orbit_the_axis_at_the_flows_omega(paper, kind, direction):
    scene = with_flow(paper, kind=kind, omega=400.0, direction=direction)
    s = FlowStream(scene, np.random.default_rng(2), n_transits=40)
    s.read_to_end()
    v = scene.flow.velocity
    sign = 1.0 if direction == "ccw" else -1.0
    assert s.probe_omega == sign * 400.0
    for t in s.truth:
        assert (t.D, t.phi) == (v.axis_D, v.axis_phi)
        assert abs(t.R - v.axis_D) <= probe_reach(scene)
        assert t.omega == pytest.approx(sign * float(v.omega_at(t.R)), rel=1e-12)
        assert t.direction == direction


def test_a_turbulent_flow_scatters_the_particles_omega(paper):
    scene = with_flow(paper, kind="solid-body", omega=400.0, turbulence=0.1)
    s = FlowStream(scene, np.random.default_rng(4), n_transits=300)
    s.read_to_end()
    om = np.array([t.omega for t in s.truth])
    assert np.log(om / 400.0).std() == pytest.approx(0.1, rel=0.2)


def test_a_flow_stream_is_reproducible_from_its_seed(paper):
    scene = with_flow(paper, kind="free-vortex", omega=400.0, turbulence=0.05, correlation_s=0.05)
    a = FlowStream(scene, np.random.default_rng(8), n_transits=8).read_to_end()
    b = FlowStream(scene, np.random.default_rng(8), n_transits=8).read_to_end()
    np.testing.assert_array_equal(a, b)


def test_orbits_flow_has_no_probe_omega(paper):
    assert FlowStream(paper, np.random.default_rng(0), n_transits=1).probe_omega is None
    with pytest.raises(SceneError):
        FlowField().probe_omega  # noqa: B018 (the property raises)
    with pytest.raises(SceneError):
        paper.with_flow({"kind": "orbits", "rate_hz": 0.0})
    assert replace(paper.flow).velocity.is_orbits


@pytest.mark.parametrize("key", ["axis_D_tolerance", "axis_phi_tolerance"])
def test_a_negative_axis_tolerance_is_refused_naming_the_key(key):
    with pytest.raises(SceneError, match=key):
        flow_from_table({"kind": "solid-body", "omega": 400.0, key: -1.0})


def test_axis_tolerances_enter_the_description_only_when_stated():
    exact = flow_from_table({"kind": "solid-body", "omega": 400.0})
    assert "axis_D_tolerance" not in exact.describe()  # so a scene's content hash is as before
    known = flow_from_table({"kind": "solid-body", "omega": 400.0, "axis_D_tolerance": 5.0})
    assert known.describe()["axis_D_tolerance"] == 5.0 and "axis_phi_tolerance" not in known.describe()
