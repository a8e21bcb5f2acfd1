"""Screens as plain data, and choosing one by name or index (no Qt here).

Screen enumeration differs between toolkits and operating systems (SLM facts Sec. 3, pitfall
1), so a screen is chosen by the name the toolkit reports (e.g. "HDMI-1") or by its index in
the toolkit's list, and a wrong choice fails with the whole list in the message.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from angvel.drivers.display.errors import ScreenNotFoundError


@dataclass(frozen=True)
class ScreenInfo:
    """One screen: ``index`` in the toolkit's list, ``name``; geometry in logical px
    (``x``, ``y``, ``width``, ``height``); ``device_pixel_ratio`` as the screen reports it
    (with Qt's high-DPI scaling off, windows on it still paint 1 logical px = 1 device px;
    the display checks the *window's* ratio).
    """

    index: int
    name: str
    x: int
    y: int
    width: int
    height: int
    device_pixel_ratio: float

    def __str__(self) -> str:
        return (
            f"{self.index}: {self.name!r} {self.width}x{self.height} px at ({self.x}, {self.y}), "
            f"devicePixelRatio {self.device_pixel_ratio:g}"
        )


def describe_screens(screens: Sequence[ScreenInfo]) -> str:
    """The screens as one line each (for error messages and ``--list-screens``)."""
    return "; ".join(str(s) for s in screens) if screens else "(no screens)"


def select_screen(screens: Sequence[ScreenInfo], wanted: str | int) -> ScreenInfo:
    """The screen called ``wanted`` (exact name first, then case-insensitive), or at index
    ``wanted`` (an int, or a string of digits that is not also a screen name).

    Raises ScreenNotFoundError naming ``wanted`` and listing every screen.
    """
    if isinstance(wanted, bool):
        raise ScreenNotFoundError(f"screen must be a name or an index, got {wanted!r}")
    if isinstance(wanted, str):
        for s in screens:
            if s.name == wanted:
                return s
        matches = [s for s in screens if s.name.casefold() == wanted.casefold()]
        if len(matches) == 1:
            return matches[0]
        if wanted.strip().isdigit():
            wanted = int(wanted)
    if isinstance(wanted, int):
        for s in screens:
            if s.index == wanted:
                return s
        raise ScreenNotFoundError(
            f"there is no screen {wanted} (indices 0..{len(screens) - 1}); screens: "
            f"{describe_screens(screens)}"
        )
    if isinstance(wanted, str):
        raise ScreenNotFoundError(f"there is no screen {wanted!r}; screens: {describe_screens(screens)}")
    raise ScreenNotFoundError(f"screen must be a name or an index, got {wanted!r}")
