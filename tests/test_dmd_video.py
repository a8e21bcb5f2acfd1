"""DMD videos: diamond-array geometry, disc rendering along the arc, bit-plane packing, the
playback sequences, and bad input refused before any device is involved."""

from __future__ import annotations

import math

import numpy as np
import pytest

from angvel.instrument.errors import ParameterError
from angvel.instrument.sim.grid import Grid
from angvel.instrument.sim.simulator import Simulator
from angvel.instrument.sim.trajectory import ArcTrajectory

from angvel.drivers.dmd import commands as c
from angvel.drivers.dmd.bitplanes import pack_bit_planes, set_plane_region, set_planes_region, unpack_bit_planes
from angvel.drivers.dmd.errors import DmdParameterError, DmdVideoError
from angvel.instrument.optics.dmd_geometry import BeamOnDmd, DiamondArray
from angvel.instrument.optics.dmd_render import DiscTransit, render_transit
from angvel.drivers.dmd.video import Playback, PlaybackMode, make_video

GRID = Grid(986, 616)  # the paper scene's grid, 7.637 µm per px
FS = 100e3
ARC = ArcTrajectory(R=1200.0, D=1250.0, phi=0.0, omega=548.0)  # paper Fig. 3c


def lit_centroid(
    placement: BeamOnDmd, image: np.ndarray
) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Beam-frame centroid (px) of the lit mirrors, computed from their physical positions,
    and the lit rows and columns."""
    rows, cols = np.nonzero(image)
    x, y = placement.mirror_beam_px(rows, cols)
    return float(x.mean()), float(y.mean()), rows, cols


# --- geometry -----------------------------------------------------------------------------------


def test_diamond_pitches_and_aspect():
    a = DiamondArray()
    assert a.column_pitch_um == pytest.approx(10.748, abs=1e-3)
    assert a.row_pitch_um == pytest.approx(5.374, abs=1e-3)
    assert a.aspect == pytest.approx(2.0)
    # Odd rows sit half a column to the right of even rows.
    assert a.mirror_u_um(1, 0) - a.mirror_u_um(0, 0) == pytest.approx(a.column_pitch_um / 2)


def test_beam_frame_conversion_is_inverse_and_centred():
    p = BeamOnDmd()
    u, v = p.to_array_um(np.array([0.0, 10.0]), np.array([0.0, 5.0]))
    assert u[0] == pytest.approx(0.5 * p.array.u_span_um[1])
    assert v[0] == pytest.approx(0.5 * p.array.v_span_um[1])
    assert u[1] - u[0] == pytest.approx(10 * 7.637) and v[1] - v[0] == pytest.approx(
        -5 * 7.637
    )  # y up
    x, y = p.to_beam_px(u, v)
    assert np.allclose(x, [0, 10]) and np.allclose(y, [0, 5])


@pytest.mark.parametrize("r", [5.0, 20.0, 60.0])
def test_disc_is_round_in_space_so_twice_as_tall_in_rows(r):
    p = BeamOnDmd()
    m = p.disc_mask(3.3, -7.1, r)
    rows = np.nonzero(m.mask.any(axis=1))[0]
    cols_even = np.nonzero(m.mask[(m.row0 % 2) :: 2].any(axis=0))[0]
    diameter_um = 2 * r * p.px_um
    assert len(rows) == pytest.approx(diameter_um / p.array.row_pitch_um, abs=2)
    assert len(cols_even) == pytest.approx(diameter_um / p.array.column_pitch_um, abs=2)
    assert len(rows) / len(cols_even) == pytest.approx(2.0, rel=0.25 if r < 10 else 0.08)
    # Area: lit mirrors × area per mirror (pitch²) ≈ π r².
    area_um2 = m.mask.sum() * p.array.mirror_pitch_um**2
    assert area_um2 == pytest.approx(math.pi * (r * p.px_um) ** 2, rel=0.06 if r < 10 else 0.02)
    img = np.zeros((1140, 912), bool)
    m.paint(img)
    x, y, _, _ = lit_centroid(p, img)
    assert (x, y) == pytest.approx((3.3, -7.1), abs=0.3)


# --- rendering --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def rendered():
    return render_transit(DiscTransit(ARC, 20.0, FS, GRID))


def test_disc_follows_the_arc(rendered):
    p = rendered.placement
    cx, cy = ARC.centre
    angles = []
    for k in range(rendered.n_frames):
        x, y, rows, cols = lit_centroid(p, rendered.binary_frame(k))
        assert (x, y) == pytest.approx((rendered.x_px[k], rendered.y_px[k]), abs=0.3)
        assert math.hypot(x - cx, y - cy) == pytest.approx(ARC.R, abs=0.3)
        # Aspect correction: the disc spans ~2× as many rows as columns, and moving by
        # Δy px moves it by Δy·px/row_pitch rows — twice the columns for the same Δx.
        row_c = p.axis_v_um / p.array.row_pitch_um - y * p.px_um / p.array.row_pitch_um
        assert rows.mean() == pytest.approx(row_c, abs=0.5)
        assert (rows.max() - rows.min()) / (np.ptp(cols) + 1) == pytest.approx(2.0, rel=0.1)
        angles.append(math.atan2(y - cy, x - cx))
    # Angular step Ω/fs per frame: exact on average (the last step is shorter, it ends at
    # the grid edge); single steps jitter by the mirror quantisation (~0.2 px on R = 1200 px).
    theta = np.unwrap(angles)[:-1]
    slope = np.polyfit(np.arange(theta.size), theta, 1)[0]
    assert slope == pytest.approx(ARC.omega / FS, rel=2e-3)
    assert np.diff(theta) == pytest.approx(ARC.omega / FS, abs=3e-4)


def test_frame_count_is_the_number_of_transit_samples(rendered, quiet_paper_scene):
    # The same transit sampled by the simulator has as many samples as the video has frames.
    sim = Simulator(quiet_paper_scene)
    gp = ARC.grid_pass(quiet_paper_scene.grid)
    assert rendered.n_frames == sim.sample_count(gp) == math.floor(gp.duration * FS) + 1
    assert np.allclose(rendered.times_s[:-1], np.arange(rendered.n_frames - 1) / FS)
    faster = render_transit(
        DiscTransit(ArcTrajectory(1200.0, 1250.0, 0.0, 2 * ARC.omega), 20.0, FS, GRID)
    )
    assert faster.n_frames == pytest.approx(rendered.n_frames / 2, abs=1)


# --- bit planes -------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 7, 23, 24])
def test_pack_unpack_round_trip_exact(n):
    rng = np.random.default_rng(n)
    planes = rng.random((n, 37, 53)) < 0.5
    frame = pack_bit_planes(planes)
    assert frame.shape == (37, 53, 3) and frame.dtype == np.uint8
    back = unpack_bit_planes(frame)
    assert np.array_equal(back[:n], planes)
    assert not back[n:].any()  # unused planes dark


def test_unpack_pack_is_a_bijection_on_24_bit_frames():
    rng = np.random.default_rng(7)
    frame = rng.integers(0, 256, size=(41, 29, 3), dtype=np.uint8)
    assert np.array_equal(pack_bit_planes(unpack_bit_planes(frame)), frame)


def test_plane_order_is_green_red_blue():
    one = np.ones((1, 2, 2), bool)
    for plane, (channel, bit) in {
        0: (1, 0),
        7: (1, 7),
        8: (0, 0),
        15: (0, 7),
        16: (2, 0),
        23: (2, 7),
    }.items():
        planes = np.zeros((24, 2, 2), bool)
        planes[plane] = one[0]
        frame = pack_bit_planes(planes)
        expected = np.zeros((2, 2, 3), np.uint8)
        expected[:, :, channel] = 1 << bit
        assert np.array_equal(frame, expected), plane
    region = np.zeros((4, 4, 3), np.uint8)
    set_plane_region(region, 9, 1, 2, np.array([[True, False]]))
    assert region[1, 2, 0] == 2 and region.sum() == 2


def test_setting_several_planes_at_once_equals_setting_them_one_by_one():
    rng = np.random.default_rng(5)
    base = rng.integers(0, 256, size=(30, 40, 3), dtype=np.uint8)
    mask = rng.random((7, 9)) < 0.5
    for planes in ((3,), (0, 9, 23), range(24), (8, 8, 15)):
        one_by_one = base.copy()
        for plane in planes:
            set_plane_region(one_by_one, plane, 4, 11, mask)
        at_once = base.copy()
        set_planes_region(at_once, planes, 4, 11, mask)
        assert np.array_equal(at_once, one_by_one), planes
    with pytest.raises(DmdParameterError, match="plane must be 0..23"):
        set_planes_region(base, (0, 24), 0, 0, mask)


def test_pack_refuses_bad_planes():
    with pytest.raises(DmdParameterError, match="1 <= n <= 24"):
        pack_bit_planes(np.zeros((25, 2, 2), bool))
    with pytest.raises(DmdParameterError, match="only 0 and 1"):
        pack_bit_planes(np.full((1, 2, 2), 2))


# --- videos -----------------------------------------------------------------------------------


def test_vsync24_video_packs_24_frames_per_video_frame(rendered):
    video = make_video(rendered.transit)
    assert video.n_binary_frames == rendered.n_frames
    assert video.n_video_frames == math.ceil(rendered.n_frames / 24)
    assert video.binary_frame_rate_hz == 1440.0
    for i in range(video.n_video_frames):
        planes = unpack_bit_planes(video.video_frame(i))
        for j, k in enumerate(range(24 * i, min(24 * i + 24, video.n_binary_frames))):
            assert np.array_equal(planes[j], rendered.binary_frame(k)), k
    k = video.n_binary_frames - 1
    assert video.locate(k) == (k // 24, k % 24)
    assert np.array_equal(video.binary_frame(k), rendered.binary_frame(k))
    last = unpack_bit_planes(video.video_frame(video.n_video_frames - 1))
    assert not last[rendered.n_frames % 24 or 24 :].any()
    seq = video.sequence
    assert seq.timing == c.ExposurePeriod(694, 694)  # 24 × 694 µs fit one 60 Hz frame
    assert [e.pattern_number for e in seq.entries] == list(range(24))
    assert seq.entries[0].trigger == c.LutTrigger.EXTERNAL_POSITIVE and seq.entries[0].buffer_swap
    assert all(e.trigger == c.LutTrigger.NONE and not e.buffer_swap for e in seq.entries[1:])
    assert video.display_schedule() == [(i, 1) for i in range(video.n_video_frames)]


def test_hold_video_plays_at_the_papers_rate(rendered):
    video = make_video(rendered.transit, Playback(mode=PlaybackMode.HOLD))
    assert video.n_video_frames == video.n_binary_frames
    assert video.playback.vsyncs_per_video_frame == round(60 / 0.225)
    assert video.binary_frame_rate_hz == pytest.approx(0.225, rel=0.01)
    planes = unpack_bit_planes(video.video_frame(3))
    assert all(np.array_equal(p, rendered.binary_frame(3)) for p in planes)
    (entry,) = video.sequence.entries
    assert entry.pattern_number == 0 and video.sequence.timing.exposure_us > 16_000


def test_shorter_exposure_uses_black_fill():
    video = make_video(DiscTransit(ARC, 20.0, FS, GRID), Playback(exposure_us=400))
    assert video.sequence.timing == c.ExposurePeriod(400, 694)
    assert all(e.black_fill for e in video.sequence.entries)


# --- bad input ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "exposure, text",
    [
        (200, "exposure 200 µs is below the DLPC350 minimum of 235 µs for 1-bit"),
        (600, "frame period − exposure = 94 µs"),
        (700, "exposure 700 µs exceeds the frame period 694 µs"),
    ],
)
def test_forbidden_exposure_is_refused(exposure, text):
    with pytest.raises(DmdParameterError, match=text):
        make_video(DiscTransit(ARC, 20.0, FS, GRID), Playback(exposure_us=exposure))


def test_trajectory_that_leaves_the_dmd_is_refused():
    # A grid wider than the mirror array (1283 × 802 px at 7.637 µm): the disc runs off it.
    big = Grid(1400, 616)
    arc = ArcTrajectory(R=300.0, D=400.0, phi=math.pi, omega=300.0)
    with pytest.raises(
        DmdVideoError, match=r"leaves the DMD: at frame \d+ .*centred at \(-6\d\d\.\d, "
    ):
        make_video(DiscTransit(arc, 20.0, FS, big))
    # An arc that fits with the beam axis at the array centre is refused when the beam axis
    # is moved 1 mm (131 px) from the top edge: the transit reaches y = +308 px.
    make_video(DiscTransit(ARC, 20.0, FS, GRID))
    p = BeamOnDmd(axis_v_um=1000.0)
    with pytest.raises(DmdVideoError, match="leaves the DMD"):
        make_video(DiscTransit(ARC, 20.0, FS, GRID), placement=p)


def test_too_fast_omega_is_refused():
    fast = ArcTrajectory(R=1200.0, D=1250.0, phi=0.0, omega=3000.0)  # 36 px per frame
    n = math.floor(fast.grid_pass(GRID).duration * FS) + 1
    assert n < 25
    with pytest.raises(
        DmdVideoError, match=rf"Ω = 3000 rad/s is too fast .* only {n} samples, fewer than 25"
    ):
        make_video(DiscTransit(fast, 20.0, FS, GRID))
    # The same Ω is fine when the frames stand for a faster sample rate.
    assert make_video(DiscTransit(fast, 20.0, 4 * FS, GRID)).n_binary_frames >= 25


def test_arc_that_misses_the_grid_and_overlong_videos_are_refused():
    with pytest.raises(DmdVideoError, match="never crosses"):
        make_video(
            DiscTransit(ArcTrajectory(R=50.0, D=3000.0, phi=0.0, omega=100.0), 20.0, FS, GRID)
        )
    with pytest.raises(DmdVideoError, match="more than max_frames = 50"):
        make_video(DiscTransit(ARC, 20.0, FS, GRID, max_frames=50))


def test_bad_parameters_name_the_value():
    with pytest.raises(ParameterError, match="disc_radius_px must be > 0, got -1.0"):
        DiscTransit(ARC, -1.0, FS, GRID)
    with pytest.raises(ParameterError, match="fs_hz"):
        DiscTransit(ARC, 20.0, float("nan"), GRID)
    with pytest.raises(ParameterError, match="leds must be an integer 0..7, got 8"):
        Playback(leds=8)
    with pytest.raises(ParameterError, match="exposure_us must be > 0 µs, got 0"):
        Playback(exposure_us=0)
