"""Bad input to the simulator: clear errors of the project's own types naming field and value."""

from __future__ import annotations

import copy
import math
import tomllib
from importlib import resources

import numpy as np
import pytest

from angvel.instrument.errors import AngvelError, ParameterError, SceneError
from angvel.instrument.sim.beams import FringeBeam, ImageBeam, PetalBeam, RingBeam
from angvel.instrument.sim.detector import DetectorModel, LowPass
from angvel.instrument.sim.grid import Grid
from angvel.instrument.sim.particle import Particle, disc_kernel
from angvel.instrument.sim.scene import load_scene, scene_from_dict
from angvel.instrument.sim.trajectory import ArcTrajectory, LineTrajectory


@pytest.fixture()
def paper_dict():
    text = (resources.files("angvel.instrument.sim") / "scenes" / "paper.toml").read_text()
    return tomllib.loads(text)


def test_paper_dict_is_valid(paper_dict):
    assert scene_from_dict(paper_dict).name == "paper"


@pytest.mark.parametrize(
    "path,key",
    [((), "colour"), (("beam",), "waist"), (("detector",), "nosie_std"), (("training",), "Omega")],
)
def test_unknown_scene_keys(paper_dict, path, key):
    d = copy.deepcopy(paper_dict)
    t = d
    for p in path:
        t = t[p]
    t[key] = 1
    with pytest.raises(SceneError, match=key):
        scene_from_dict(d)


@pytest.mark.parametrize(
    "section,key,value,match",
    [
        ("particle", "radius", -5.0, "particle.radius"),
        ("particle", "radius", 0.0, "particle.radius"),
        ("beam", "w0", 0.0, "beam.w0"),
        ("beam", "w0", -3.0, "beam.w0"),
        ("beam", "w0", math.nan, "beam.w0"),
        ("beam", "l", 4.5, "beam.l"),
        ("beam", "l", 0, "beam.l"),
        ("beam", "l", "four", "beam.l"),
        ("beam", "p", -1, "beam.p"),
        ("sampling", "fs", 0.0, "sampling.fs"),
        ("sampling", "fs", math.inf, "sampling.fs"),
        ("detector", "noise_std", -1.0, "detector.noise_std"),
        ("detector", "gain", math.nan, "detector.gain"),
        ("training", "R", [500.0, 100.0], "training.R"),
        ("training", "omega", [-5.0, 10.0], "training.omega"),
        ("training", "direction", "up", "training.direction"),
        ("grid", "width", 10.5, "grid.width"),
        ("particle", "kernel", "square", "particle.kernel"),
    ],
)
def test_bad_scene_values_name_the_field(paper_dict, section, key, value, match):
    d = copy.deepcopy(paper_dict)
    d[section][key] = value
    with pytest.raises(SceneError, match=match.replace(".", r"\.")):
        scene_from_dict(d)


def test_lowpass_above_nyquist_is_refused(paper_dict):
    d = copy.deepcopy(paper_dict)
    d["detector"]["lowpass"] = {"kind": "butterworth", "cutoff_hz": 60000.0, "order": 4}
    with pytest.raises(SceneError, match="cutoff_hz"):
        scene_from_dict(d)


def test_unknown_scene_name_and_bad_toml(tmp_path):
    with pytest.raises(SceneError, match="unknown scene 'papre'"):
        load_scene("papre")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\n[beam\n")
    with pytest.raises(SceneError, match="not valid TOML"):
        load_scene(bad)
    with pytest.raises(SceneError, match="could not be read"):
        load_scene(tmp_path / "missing.toml")


def test_image_beam_scene_resolves_relative_path(tmp_path):
    img = np.zeros((64, 64))
    img[20:44, 20:44] = 3.0
    np.save(tmp_path / "profile.npy", img)
    (tmp_path / "s.toml").write_text(
        'name = "measured"\n[beam]\nkind = "image"\npath = "profile.npy"\nscale = 2.0\n'
        "[particle]\nradius = 3.0\n"
    )
    scene = load_scene(tmp_path / "s.toml")
    assert isinstance(scene.beam, ImageBeam)
    assert scene.beam.intensity(np.array([0.0]), np.array([0.0]))[0] == pytest.approx(1.0)
    assert scene.grid.width > 2 * 64  # sized to the beam and the particle


@pytest.mark.parametrize(
    "make,match",
    [
        (lambda: PetalBeam(l=2.5, w0=10), "beam.l"),
        (lambda: PetalBeam(l=True, w0=10), "beam.l"),
        (lambda: RingBeam(l=3, w0=0), "beam.w0"),
        (lambda: FringeBeam(fringe_spacing=-1), "beam.fringe_spacing"),
        (lambda: ImageBeam(np.full((4, 4), np.nan)), "non-finite"),
        (lambda: ImageBeam(-np.ones((4, 4))), "negative"),
        (lambda: ImageBeam(np.zeros((4, 4))), "all zero"),
        (lambda: ImageBeam(np.ones(8)), "2-D"),
        (lambda: Particle(radius=-1), "particle.radius"),
        (lambda: disc_kernel(math.nan), "particle.radius"),
        (lambda: Grid(1, 10), "grid.width"),
        (lambda: ArcTrajectory(R=-1, D=10, phi=0, omega=1), "R"),
        (lambda: ArcTrajectory(R=1, D=-10, phi=0, omega=1), "D"),
        (lambda: ArcTrajectory(R=1, D=10, phi=math.nan, omega=1), "phi"),
        (lambda: ArcTrajectory(R=1, D=10, phi=0, omega=0), "omega"),
        (lambda: ArcTrajectory(R=1, D=10, phi=0, omega=math.inf), "omega"),
        (lambda: LineTrajectory(0, 0, 0, -5), "speed"),
        (lambda: DetectorModel(noise_std=-1), "detector.noise_std"),
        (lambda: DetectorModel(adc_bits=8), "adc_range"),
        (lambda: DetectorModel(adc_bits=8, adc_range=(1.0, 1.0)), "adc_range"),
        (lambda: LowPass("chebyshev", 100.0), "kind"),
        (lambda: LowPass("butterworth", 100.0, order=0), "order"),
    ],
)
def test_bad_parameters_raise_parameter_errors(make, match):
    with pytest.raises(ParameterError, match=match):
        make()


def test_errors_share_one_root():
    assert issubclass(SceneError, AngvelError) and issubclass(ParameterError, AngvelError)


def test_noisy_scene_needs_an_explicit_generator(paper_scene):
    from angvel.instrument.sim.simulator import Simulator

    with pytest.raises(ParameterError, match="Generator"):
        Simulator(paper_scene).transit(ArcTrajectory(R=400, D=340.3, phi=-0.178, omega=250))
