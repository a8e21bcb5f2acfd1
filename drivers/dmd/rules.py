"""The DLPC350's own timing and LUT rules, as numbers (facts sheet §2.4–2.6).

Used by the host-side check of a pattern sequence (:mod:`angvel.drivers.dmd.sequence`), which
refuses a sequence before anything is sent, and by the emulator's validation (0x1A1A),
which reports the same conditions as result bits.
"""

from __future__ import annotations

#: Minimum pattern exposure by bit depth, µs (TI SDK ``MININUM()``, TI GUI ``min_pat_exposure``).
MIN_EXPOSURE_US: dict[int, int] = {
    1: 235,
    2: 700,
    3: 1570,
    4: 1700,
    5: 2000,
    6: 2500,
    7: 4500,
    8: 8333,
}
#: Exposure must equal the frame period or be at least this much shorter, µs.
PERIOD_GAP_US = 230
#: Largest exposure / frame period TI's SDK accepts, µs.
MAX_EXPOSURE_US = 200_000_000
#: Pattern LUT and image LUT sizes.
MAX_PATTERN_LUT_ENTRIES = 128
MAX_IMAGE_LUT_ENTRIES = 64
#: Bit planes in one 24-bit frame buffer (one video frame).
PLANES_PER_BUFFER = 24
#: 1-bit pattern numbers with a special meaning: 24 black fill, 25 white fill, 0x3F no pattern.
BLACK_PATTERN = 24
WHITE_PATTERN = 25
NO_PATTERN = 0x3F
#: Video-port frame rate the LCr4500 EDID offers at 912 × 1140, Hz.
VIDEO_RATE_HZ = 60.0


def patterns_per_buffer(bit_depth: int) -> int:
    """How many ``bit_depth``-bit patterns one 24-plane buffer holds: ⌊24 / depth⌋
    (1 → 24 … 8 → 3; pattern numbers 0 … that − 1)."""
    return PLANES_PER_BUFFER // bit_depth


def pattern_number_allowed(pattern_number: int, bit_depth: int) -> bool:
    """True if the DLPC350 accepts ``pattern_number`` at ``bit_depth`` (1–8): a plane group
    inside the 24-plane buffer, or for 1 bit also black (24) and white (25) fill, or 0x3F
    (no pattern) at any depth."""
    if not 1 <= bit_depth <= 8:
        return False
    if pattern_number == NO_PATTERN:
        return True
    if bit_depth == 1 and pattern_number in (BLACK_PATTERN, WHITE_PATTERN):
        return True
    return 0 <= pattern_number < patterns_per_buffer(bit_depth)


def vsync_budget_us(video_rate_hz: float = VIDEO_RATE_HZ) -> float:
    """Time between two VSYNCs, µs: in VSYNC trigger mode every pattern of one input frame
    must have finished within it."""
    return 1e6 / video_rate_hz
