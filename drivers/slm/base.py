"""The abstract base of every SLM driver (one ABC per device kind, INSTRUMENT_ANCHORS Lesson 2).

Public methods check state and input, then call the ``_do_*`` hook a driver implements:

=================  ===========================  ==============================================
public             hook                         contract
=================  ===========================  ==============================================
``open()``         ``_do_open()``               acquire the device; idempotent
``close()``        ``_do_close()``              release it; idempotent, safe after a failure
``show(frame)``    ``_do_show(gray)``           display a validated (rows, cols) gray frame
``identity()``     ``_do_identity()``           vendor/model/serial of the open device
=================  ===========================  ==============================================

``constraints`` is the :class:`~angvel.instrument.optics.slm_models.SLMModel` (resolution, pitch, bit depth,
stroke). A frame is validated before the hook sees it: shape (height, width), an unsigned
integer dtype wide enough for the bit depth, levels below 2^bit_depth. Real drivers (e.g. a
fullscreen Qt window on the SLM's screen) and :class:`~angvel.drivers.slm.simulated.SimulatedSLM`
implement the same hooks, so callers cannot tell them apart.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np

from angvel.drivers.slm.errors import HologramFormatError, SlmStateError
from angvel.instrument.optics.hologram import Hologram
from angvel.instrument.optics.slm_models import SLMModel


@dataclass(frozen=True)
class SLMIdentity:
    """Who the open device says it is: vendor, model, serial number and driver name."""

    vendor: str
    model: str
    serial: str
    driver: str


class SpatialLightModulator(abc.ABC):
    """A phase-only SLM that shows 8-bit (or deeper) gray-level frames.

    model: the panel specification (its :attr:`constraints`). Use as a context manager to
    open and close. Raises SlmStateError when used closed, HologramFormatError for bad frames.
    """

    def __init__(self, model: SLMModel) -> None:
        self._model = model
        self._is_open = False
        self._frame: np.ndarray | None = None

    # -- state ----------------------------------------------------------------------------

    @property
    def constraints(self) -> SLMModel:
        """The panel specification: resolution, pitch, bit depth, phase stroke."""
        return self._model

    @property
    def is_open(self) -> bool:
        """True between a successful :meth:`open` and :meth:`close`."""
        return self._is_open

    @property
    def frame(self) -> np.ndarray | None:
        """The gray frame last shown (read-only), or None."""
        return self._frame

    def open(self) -> None:
        """Acquire the device (idempotent)."""
        if self._is_open:
            return
        self._do_open()
        self._is_open = True

    def close(self) -> None:
        """Release the device (idempotent); the shown frame is forgotten."""
        if not self._is_open:
            return
        try:
            self._do_close()
        finally:
            self._is_open = False
            self._frame = None

    def __enter__(self) -> "SpatialLightModulator":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _require_open(self, what: str) -> None:
        if not self._is_open:
            raise SlmStateError(f"cannot {what}: the {self._model.name} SLM is not open")

    # -- operations -----------------------------------------------------------------------

    def show(self, hologram: Hologram | np.ndarray) -> None:
        """Display a hologram (its gray levels) or a raw gray frame of shape (height, width).

        Raises SlmStateError if closed; HologramFormatError for a hologram made for another
        panel, a wrong shape, a non-integer dtype or levels ≥ 2^bit_depth.
        """
        self._require_open("show a frame")
        if isinstance(hologram, Hologram):
            if hologram.model.shape != self._model.shape or hologram.model.pitch_um != self._model.pitch_um:
                raise HologramFormatError(
                    f"hologram made for {hologram.model.name} {hologram.model.shape} cannot be "
                    f"shown on {self._model.name} {self._model.shape}"
                )
            gray = hologram.gray
        else:
            gray = np.asarray(hologram)
        frame = self._validate(gray)
        self._do_show(frame)
        self._frame = frame

    def identity(self) -> SLMIdentity:
        """Vendor, model, serial and driver of the open device. Raises SlmStateError if closed."""
        self._require_open("read the identity")
        return self._do_identity()

    def _validate(self, gray: np.ndarray) -> np.ndarray:
        m = self._model
        if gray.shape != m.shape:
            raise HologramFormatError(
                f"frame shape {gray.shape} does not match {m.name} (rows, cols) = {m.shape}"
            )
        if not np.issubdtype(gray.dtype, np.unsignedinteger) or gray.dtype.itemsize * 8 < m.bit_depth:
            raise HologramFormatError(
                f"frame dtype {gray.dtype} cannot hold {m.bit_depth}-bit gray levels "
                f"(use {'uint8' if m.bit_depth <= 8 else 'uint16'})"
            )
        top = int(gray.max())
        if top >= m.levels:
            raise HologramFormatError(
                f"frame has gray level {top}, above the {m.bit_depth}-bit maximum {m.levels - 1}"
            )
        frame = np.array(gray, copy=True)
        frame.setflags(write=False)
        return frame

    # -- hooks ----------------------------------------------------------------------------

    @abc.abstractmethod
    def _do_open(self) -> None:
        """Acquire the device (called only when closed)."""

    @abc.abstractmethod
    def _do_close(self) -> None:
        """Release the device (called only when open)."""

    @abc.abstractmethod
    def _do_show(self, gray: np.ndarray) -> None:
        """Display a validated, read-only (height, width) gray frame."""

    @abc.abstractmethod
    def _do_identity(self) -> SLMIdentity:
        """The open device's identity."""
