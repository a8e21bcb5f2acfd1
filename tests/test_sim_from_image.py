"""A scene from a camera image of the probe: tested on images the simulator and the SLM optics make."""

from __future__ import annotations

import math

import numpy as np
import pytest

from angvel.instrument.cli import main
from angvel.instrument.sim.beams import PetalBeam, RingBeam
from angvel.instrument.sim.from_image import (
    BeamImageError,
    analyze_beam_image,
    load_beam_image,
    scene_from_image,
)
from angvel.instrument.sim.scene import load_scene
from angvel.instrument.sim.simulator import Simulator
from angvel.instrument.sim.trajectory import ArcTrajectory
from angvel.instrument.validate.xcorr import normalized_max_xcorr as burst_correlation

CAMERA_PITCH_UM = 5.2
MAGNIFICATION = 0.5  # the DMD plane imaged onto the camera, demagnified
GRID_PITCH_UM = 7.637
SIM_PX_PER_CAMERA_PX = CAMERA_PITCH_UM / (MAGNIFICATION * GRID_PITCH_UM)


def camera_image(beam, *, shape=(640, 600), centre_offset=(12.3, -7.8), peak=40_000.0, dark_level=500.0,
                 read_noise=20.0, rng=None, dtype=np.uint16):
    """What a 16-bit camera sees of ``beam`` (beam frame in px of the scene grid), with a dark
    level and read noise; returns (image, dark frame)."""
    rng = rng or np.random.default_rng(0)
    h, w = shape
    rows, cols = np.indices(shape, dtype=np.float64)
    rc = ((h - 1) / 2 + centre_offset[0], (w - 1) / 2 + centre_offset[1])
    x = (cols - rc[1]) * SIM_PX_PER_CAMERA_PX
    y = (rc[0] - rows) * SIM_PX_PER_CAMERA_PX
    intensity = beam.intensity(x, y)
    dark = dark_level + read_noise * rng.standard_normal(shape)
    img = peak * intensity / intensity.max() + dark_level + read_noise * rng.standard_normal(shape)
    full = np.iinfo(dtype).max
    return np.clip(np.rint(img), 0, full).astype(dtype), np.rint(dark)


def analyze(img, dark=None, **kw):
    return analyze_beam_image(img, CAMERA_PITCH_UM, dark=dark, magnification=MAGNIFICATION,
                              grid_pitch_um=GRID_PITCH_UM, **kw)


@pytest.mark.parametrize("l, turn", [(4, 0.1), (4, -0.05), (2, 0.3), (6, 0.02)])
def test_finds_l_centre_scale_and_orientation(l, turn):
    beam = PetalBeam(l=l, w0=93.84, phase=2 * l * turn)  # petals turned by `turn` rad
    img, dark = camera_image(beam)
    rep = analyze(img, dark)
    assert rep.usable, rep.problems
    assert rep.l == l
    h, w = img.shape
    assert rep.centre_rc == pytest.approx(((h - 1) / 2 + 12.3, (w - 1) / 2 - 7.8), abs=0.5)
    assert rep.scale == pytest.approx(SIM_PX_PER_CAMERA_PX, rel=1e-12)
    period = math.pi / l  # petals repeat every π/l
    d = (rep.orientation - turn) % period
    assert min(d, period - d) < 0.01
    assert rep.ring_radius * rep.scale == pytest.approx(beam.ring_radius, rel=0.03)
    assert rep.snr > 500


def test_the_scene_made_from_an_image_gives_the_bursts_of_the_beam_it_shows(tmp_path):
    truth_scene = load_scene("paper")
    img, dark = camera_image(PetalBeam(l=4, w0=93.84, phase=2 * 4 * 0.07))
    rep = analyze(img, dark, expected_l=4)
    path = scene_from_image(rep, tmp_path / "lab-beam.toml", template="paper")
    scene = load_scene(path)
    assert scene.beam.describe()["kind"] == "image"
    assert scene.fit_slots == 8
    assert scene.beam.petal_radius == pytest.approx(truth_scene.beam.petal_radius, rel=0.03)
    # the image is turned back so that petals sit at φ = kπ/4, as in the paper scene
    quiet = scene.with_detector(noise_std=0.0)
    ref = truth_scene.with_detector(noise_std=0.0)
    sim_img, sim_ref = Simulator(quiet), Simulator(ref)
    for R, D, phi, omega in [(400.0, 340.3, -0.178, 250.0), (600.0, 500.0, 0.6, 700.0), (250.0, 420.0, 0.9, 120.0)]:
        tr = ArcTrajectory(R=R, D=D, phi=phi, omega=omega)
        a = sim_img.transit(tr, noise=False).signal
        b = sim_ref.transit(tr, noise=False).signal
        assert burst_correlation(a, b) > 0.99


def test_an_image_the_slm_optics_make_is_recognised():
    from angvel.drivers.slm.simulated import SimulatedSLM
    from angvel.instrument.optics.carrier import BlazedCarrier
    from angvel.instrument.optics.fields import InputBeam
    from angvel.instrument.optics.hologram import petal_hologram
    from angvel.instrument.optics.relay import Iris, Telescope4f
    from angvel.instrument.optics.slm_models import slm_model
    from angvel.instrument.sim.grid import Grid

    panel = slm_model("PLUTO-2").cropped(384, 384)
    grid = Grid(480, 480)
    carrier = BlazedCarrier(8.0, 0.0)
    w_slm_um, w_dmd_px = 480.0, 60.0
    telescope = Telescope4f(focal_length_1_mm=200.0, magnification=w_dmd_px * grid.pixel_pitch_um / w_slm_um)
    iris = Iris.on_order(carrier, panel.pitch_um, telescope, order=1)
    slm = SimulatedSLM(panel, InputBeam(2.5 * w_slm_um), telescope, iris)
    with slm:
        slm.show(petal_hologram(3, w_slm_um, panel, carrier=carrier))
        intensity = slm.dmd_intensity(grid)
    rng = np.random.default_rng(4)
    img = 3000 * intensity + 2.0 * rng.standard_normal(intensity.shape)
    rep = analyze_beam_image(img, grid.pixel_pitch_um, grid_pitch_um=grid.pixel_pitch_um)
    assert rep.usable, rep.problems
    assert rep.l == 3
    assert rep.scale == 1.0


def test_a_saturated_image_is_refused_with_the_fix(tmp_path):
    img, dark = camera_image(PetalBeam(l=4, w0=93.84), peak=90_000.0)  # clips at 65535
    rep = analyze(img, dark)
    assert not rep.usable
    assert any("saturated" in p and "exposure" in p for p in rep.problems)
    with pytest.raises(BeamImageError, match="saturated"):
        scene_from_image(rep, tmp_path / "s.toml")
    assert not (tmp_path / "s.toml").exists()


def test_a_noisy_image_is_refused():
    img, dark = camera_image(PetalBeam(l=4, w0=93.84), peak=200.0, read_noise=40.0)
    rep = analyze(img)
    assert any("too noisy" in p for p in rep.problems)


def test_a_beam_cut_by_the_border_is_refused():
    img, dark = camera_image(PetalBeam(l=4, w0=93.84), centre_offset=(0.0, 200.0))
    rep = analyze(img, dark)
    assert any("cut by the image border" in p for p in rep.problems)


def test_a_ring_has_no_petals():
    img, dark = camera_image(RingBeam(l=4, w0=93.84))
    rep = analyze(img, dark)
    assert any("no petals" in p for p in rep.problems)


def test_an_unexpected_l_is_a_problem(tmp_path):
    img, dark = camera_image(PetalBeam(l=3, w0=93.84))
    rep = analyze(img, dark, expected_l=4)
    assert any("l = 3 was found" in p for p in rep.problems)
    ok = analyze(img, dark)
    with pytest.raises(BeamImageError, match="template scene 'paper' has l = 4"):
        scene_from_image(ok, tmp_path / "s.toml", template="paper")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"camera_pitch_um": 0.0}, "camera_pitch_um"),
        ({"camera_pitch_um": float("nan")}, "camera_pitch_um"),
        ({"magnification": -1.0}, "magnification"),
    ],
)
def test_bad_pitches_are_refused(kwargs, match):
    img, _ = camera_image(PetalBeam(l=4, w0=93.84), shape=(64, 64))
    args = {"camera_pitch_um": CAMERA_PITCH_UM, **kwargs}
    with pytest.raises(BeamImageError, match=match):
        analyze_beam_image(img, **args)


def test_bad_arrays_are_refused(tmp_path):
    with pytest.raises(BeamImageError, match="2-D"):
        analyze_beam_image(np.zeros((4, 4, 4)), 5.0)
    img, _ = camera_image(PetalBeam(l=4, w0=93.84), shape=(64, 64))
    with pytest.raises(BeamImageError, match="dark frame has shape"):
        analyze_beam_image(img, 5.0, dark=np.zeros((63, 64)))
    (tmp_path / "junk.png").write_bytes(b"not a png")
    with pytest.raises(BeamImageError, match="could not be read"):
        load_beam_image(tmp_path / "junk.png")


def test_command_line_writes_a_loadable_scene(tmp_path, capsys):
    img, dark = camera_image(PetalBeam(l=4, w0=93.84, phase=0.4))
    np.save(tmp_path / "beam.npy", img)
    np.save(tmp_path / "dark.npy", dark)
    from PIL import Image

    Image.fromarray(img).save(tmp_path / "beam.png")
    for name in ("beam.npy", "beam.png"):
        out = tmp_path / f"scene-{name[-3:]}.toml"
        status = main(["scene", "from-image", str(tmp_path / name), "--camera-pitch-um", str(CAMERA_PITCH_UM),
                       "--magnification", str(MAGNIFICATION), "--dark", str(tmp_path / "dark.npy"),
                       "--l", "4", "--out", str(out)])
        assert status == 0
        assert load_scene(out).fit_slots == 8
    assert "l = 4" in capsys.readouterr().out
