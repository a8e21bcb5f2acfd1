"""Frame checks, bit-for-bit comparison and screen choice of the pixel-exact display (no Qt)."""

from __future__ import annotations

import numpy as np
import pytest

from angvel.drivers.display import (
    DisplayFrameError,
    ScreenInfo,
    ScreenNotFoundError,
    as_display_frame,
    compare_frames,
    select_screen,
)

SCREENS = [
    ScreenInfo(0, "DP-1", 0, 0, 1920, 1080, 1.0),
    ScreenInfo(1, "HDMI-1", 1920, 0, 1024, 768, 1.0),
    ScreenInfo(2, "HDMI-2", 2944, 0, 912, 1140, 1.0),
]


def test_screen_by_name_and_index():
    assert select_screen(SCREENS, "HDMI-2").index == 2
    assert select_screen(SCREENS, "hdmi-1").index == 1
    assert select_screen(SCREENS, 0).name == "DP-1"
    assert select_screen(SCREENS, "1").name == "HDMI-1"


@pytest.mark.parametrize("wanted", ["HDMI-9", 7, "7"])
def test_missing_screen_names_it_and_lists_the_screens(wanted):
    with pytest.raises(ScreenNotFoundError) as info:
        select_screen(SCREENS, wanted)
    text = str(info.value)
    assert str(wanted) in text
    for s in SCREENS:
        assert s.name in text


def test_frames_must_be_uint8_gray_or_rgb():
    assert as_display_frame(np.zeros((4, 5), np.uint8)).shape == (4, 5)
    assert as_display_frame(np.zeros((4, 5, 3), np.uint8)).shape == (4, 5, 3)
    for bad in (np.zeros((4, 5), np.uint16), np.zeros((4, 5, 4), np.uint8), np.zeros(5, np.uint8)):
        with pytest.raises(DisplayFrameError):
            as_display_frame(bad)


def test_comparison_finds_one_changed_bit():
    rng = np.random.default_rng(3)
    frame = rng.integers(0, 256, (40, 30, 3), dtype=np.uint8)
    assert compare_frames(frame, frame.copy()) is None
    shown = frame.copy()
    shown[17, 9, 1] ^= 1  # one bit plane of one pixel
    mismatch = compare_frames(frame, shown)
    assert mismatch is not None and mismatch.pixels == 1 and mismatch.first == (17, 9)
    gray = frame[:, :, 0]
    assert compare_frames(gray, np.repeat(gray[:, :, None], 3, axis=2)) is None
    assert compare_frames(gray, frame[:20]) is not None
