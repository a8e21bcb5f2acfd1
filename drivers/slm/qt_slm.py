"""A real SLM driver: the panel is a monitor, driven by a pixel-exact full-screen Qt window.

Phase-only SLMs such as the SDE1024 take their 8-bit gray frame as a video signal on an extra
display (SLM facts Sec. 3). :class:`QtSLM` implements :class:`~angvel.drivers.slm.base.SpatialLightModulator`
with a :class:`~angvel.drivers.display.qt.PixelExactDisplay` on the SLM's screen: every frame is read
back from the window and compared bit for bit before ``show`` returns, then the driver waits
``settle_s`` for the liquid crystal (facts Sec. 3, pitfall 5: 0.15–0.3 s seen in other drivers).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from angvel.drivers.slm.base import SLMIdentity, SpatialLightModulator
from angvel.drivers.slm.errors import HologramFormatError, SlmStateError
from angvel.instrument.optics.slm_models import SLMModel

if TYPE_CHECKING:  # imported on open only: importing the SLM drivers needs no Qt module
    from angvel.drivers.display.qt import PixelExactDisplay, ScreenSink

#: Default wait after a new frame for the liquid crystal to settle, s.
DEFAULT_SETTLE_S = 0.2


class QtSLM(SpatialLightModulator):
    """An SLM panel shown as a full-screen window on ``screen`` (name or index).

    model: the panel (its resolution must be the screen's native mode); serial: reported by
    :meth:`identity`; settle_s: wait after each frame, s; verify: read each frame back; sink:
    what is plugged into the screen (:data:`angvel.drivers.display.qt.ScreenSink`: on a rig
    of simulated devices, the simulated panel that reads the screen). Raises (on open) ScreenNotFoundError listing the screens, DisplayGeometryError if the
    screen is not the panel's size, DisplayBackendError without PySide6; HologramFormatError
    for panels deeper than 8 bits (a video signal carries 8 bits per channel).
    """

    def __init__(
        self,
        model: SLMModel,
        screen: str | int,
        *,
        serial: str = "",
        settle_s: float = DEFAULT_SETTLE_S,
        verify: bool = True,
        sink: ScreenSink | None = None,
    ) -> None:
        super().__init__(model)
        if model.bit_depth > 8:
            raise HologramFormatError(
                f"{model.name} has {model.bit_depth}-bit levels; a display window carries 8 bits"
            )
        self._screen = screen
        self._serial = str(serial)
        self._settle_s = float(settle_s)
        self._verify = bool(verify)
        self._sink = sink
        self._display: PixelExactDisplay | None = None

    def _do_open(self) -> None:
        from angvel.drivers.display.errors import DisplayGeometryError
        from angvel.drivers.display.qt import PixelExactDisplay

        display = PixelExactDisplay(self._screen, verify=self._verify, sink=self._sink)
        info = display.open()
        if (info.width, info.height) != (self._model.width, self._model.height):
            display.close()
            raise DisplayGeometryError(
                f"screen {info.name!r} is {info.width}x{info.height} px, the {self._model.name} panel "
                f"{self._model.width}x{self._model.height}: choose the SLM's screen and its native mode"
            )
        display.show(np.zeros(self._model.shape, dtype=np.uint8))
        self._display = display

    def _do_close(self) -> None:
        display, self._display = self._display, None
        if display is not None:
            display.close()

    def _do_show(self, gray: np.ndarray) -> None:
        if self._display is None:
            raise SlmStateError(f"the {self._model.name} window is not open")
        self._display.show(np.asarray(gray, dtype=np.uint8))
        if self._settle_s > 0:
            time.sleep(self._settle_s)

    def _do_identity(self) -> SLMIdentity:
        assert self._display is not None and self._display.screen is not None
        return SLMIdentity(
            vendor=self._model.vendor,
            model=self._model.name,
            serial=self._serial,
            driver=f"qt screen {self._display.screen.name!r}",
        )

    def read_back(self) -> np.ndarray:
        """The gray frame the window shows now ((rows, cols) uint8, red channel of the
        read-back). Raises SlmStateError if closed."""
        self._require_open("read the window back")
        assert self._display is not None
        return self._display.read_back()[:, :, 0].copy()
