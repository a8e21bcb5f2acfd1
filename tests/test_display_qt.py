"""The pixel-exact Qt display offscreen: 8-bit holograms and 24-bit DMD frames come back bit
for bit, on the screen chosen by name or index, at devicePixelRatio 1 and 2; a missing screen,
a wrong frame size and a tampered image are caught. Skipped without PySide6."""

from __future__ import annotations

import math

import numpy as np
import pytest

# Offscreen screens (tests/rig_helpers.OFFSCREEN_SCREENS), set before Qt is imported.
from rig_helpers import use_offscreen_screens  # noqa: E402

_CONFIG = use_offscreen_screens()

pytest.importorskip("PySide6")

from angvel.drivers.display import (  # noqa: E402
    DisplayGeometryError,
    DisplayStateError,
    DisplayVerificationError,
    ScreenNotFoundError,
)
from angvel.drivers.display import qt as qtdisplay  # noqa: E402
from angvel.drivers.display.qt import PixelExactDisplay, list_screens  # noqa: E402


@pytest.fixture(scope="module")
def screens():
    found = list_screens()
    if "SLM" not in [s.name for s in found]:
        pytest.skip("a Qt application with other screens was started before this module")
    return found


def test_the_screens_are_listed(screens):
    assert [s.name for s in screens if s.name in ("SLM", "DMD")] != []


def test_hologram_round_trips_bit_for_bit(screens):
    from angvel.instrument.optics.hologram import petal_hologram
    from angvel.instrument.optics.slm_models import slm_model

    hologram = petal_hologram(4, 1000.0, slm_model("SDE1024"))
    noise = np.random.default_rng(7).integers(0, 256, (768, 1024), dtype=np.uint8)
    with PixelExactDisplay("SLM") as display:
        for gray in (hologram.gray, noise):
            display.show(gray)  # verifies by itself
            back = display.read_back()
            assert back.shape == (768, 1024, 3)
            assert np.array_equal(back[:, :, 0], gray)
            assert np.array_equal(back[:, :, 1], gray) and np.array_equal(back[:, :, 2], gray)


def test_dmd_video_frame_round_trips_bit_for_bit(screens):
    from angvel.drivers.dmd.bitplanes import unpack_bit_planes
    from angvel.drivers.dmd.video import make_video
    from angvel.instrument.optics.dmd_render import DiscTransit
    from angvel.instrument.sim.grid import Grid
    from angvel.instrument.sim.trajectory import ArcTrajectory

    video = make_video(DiscTransit(ArcTrajectory(1200.0, 1250.0, 0.0, 548.0), 20.0, 100e3, Grid(986, 616)))
    frame = video.video_frame(1)  # 24 discs in 24 bit planes
    index = [s.index for s in screens if s.name == "DMD"][0]
    with PixelExactDisplay(index) as display:  # chosen by index this time
        display.show(frame)
        back = display.read_back()
    assert np.array_equal(back, frame)
    planes = unpack_bit_planes(back)
    assert all(np.array_equal(planes[k], video.binary_frame(24 + k)) for k in range(24))


def test_high_dpi_screen_is_painted_one_to_one(screens):
    rng = np.random.default_rng(11)
    with PixelExactDisplay("HiDPI") as display:
        ratio = display.device_pixel_ratio
        w, h = round(456 * ratio), round(570 * ratio)
        frame = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        display.show(frame)
        assert np.array_equal(display.read_back(), frame)


def test_missing_screen_is_named_and_the_screens_listed(screens):
    with pytest.raises(ScreenNotFoundError) as info:
        PixelExactDisplay("HDMI-9").open()
    assert "HDMI-9" in str(info.value) and "SLM" in str(info.value) and "DMD" in str(info.value)
    with pytest.raises(ScreenNotFoundError):
        PixelExactDisplay(len(screens) + 3).open()


def test_a_frame_of_the_wrong_size_is_refused(screens):
    with PixelExactDisplay("SLM") as display:
        with pytest.raises(DisplayGeometryError, match="1024x768"):
            display.show(np.zeros((1140, 912, 3), np.uint8))
    with pytest.raises(DisplayStateError):
        display.show(np.zeros((768, 1024), np.uint8))


def test_a_tampered_image_fails_the_read_back(screens, monkeypatch):
    """The verification can fail: one pixel painted one gray level off is caught."""
    original = qtdisplay._to_qimage

    def off_by_one(frame, ratio):
        bad = frame.copy()
        bad[100, 200] ^= 1
        return original(bad, ratio)

    gray = np.full((768, 1024), 128, np.uint8)
    with PixelExactDisplay("SLM") as display:
        monkeypatch.setattr(qtdisplay, "_to_qimage", off_by_one)
        with pytest.raises(DisplayVerificationError, match=r"\(100, 200\)"):
            display.show(gray)


def test_qt_slm_shows_holograms(screens):
    from angvel.drivers.slm.qt_slm import QtSLM
    from angvel.instrument.optics.hologram import petal_hologram
    from angvel.instrument.optics.slm_models import slm_model

    model = slm_model("SDE1024")
    hologram = petal_hologram(3, 1000.0, model, relative_phase=math.pi / 3)
    with QtSLM(model, "SLM", serial="T-1", settle_s=0.0) as slm:
        slm.show(hologram)
        assert np.array_equal(slm.read_back(), hologram.gray)
        ident = slm.identity()
        assert ident.model == "SDE1024" and "SLM" in ident.driver
    with pytest.raises(DisplayGeometryError, match="PLUTO-2"):
        QtSLM(slm_model("PLUTO-2"), "SLM", settle_s=0.0).open()


def test_qt_video_port_plays_a_held_video(screens):
    from angvel.drivers.dmd.qt_video import QtVideoPort
    from angvel.drivers.dmd.video import Playback, PlaybackMode, make_video
    from angvel.instrument.optics.dmd_render import DiscTransit
    from angvel.instrument.sim.grid import Grid
    from angvel.instrument.sim.trajectory import ArcTrajectory

    transit = DiscTransit(ArcTrajectory(1200.0, 1250.0, 0.0, 655.0), 20.0, 100e3, Grid(986, 616))
    video = make_video(transit, Playback(mode=PlaybackMode.HOLD, hold_s=1 / 60))
    port = QtVideoPort("DMD", verify="all")
    try:
        record = port.play(video)
    finally:
        port.close()
    assert record.flip_s.size == video.n_video_frames
    assert np.all(np.diff(record.flip_s) > 0)
