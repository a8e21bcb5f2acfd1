"""A simulated SLM whose optics are computed: the shown gray frame sets the beam at the DMD.

Chain (:mod:`angvel.instrument.optics.relay`): gray g → phase θ = φ_true(g) of the panel's *actual*
response → E_in·e^{iθ} → Fourier plane of L1 → iris → 4f image at the DMD (magnification M,
inverted). A wrong hologram therefore gives a wrong beam, and the imperfections are physical:

- ``input_beam``: the real illumination (e.g. :class:`~angvel.instrument.optics.fields.InputBeam` with a
  halo), which may differ from the Gaussian the hologram was designed for;
- ``response``: the real gray → phase curve, which may differ from the calibration LUT the
  hologram was quantised with (a phase LUT error); default: the model's affine calibration.

:meth:`SimulatedSLM.dmd_intensity` returns the peak-normalised intensity on an
``angvel.instrument.sim.grid.Grid`` of DMD pixels; :meth:`SimulatedSLM.dmd_beam` wraps it as an
``angvel.instrument.sim.beams.ImageBeam`` for the simulator.
"""

from __future__ import annotations

import numpy as np

from angvel.instrument.sim.beams import ImageBeam
from angvel.instrument.sim.grid import Grid

from angvel.drivers.slm.base import SLMIdentity, SpatialLightModulator
from angvel.drivers.slm.errors import SlmParameterError, SlmStateError
from angvel.instrument.optics.fields import InputBeam
from angvel.instrument.optics.lut import PhaseLUT
from angvel.instrument.optics.slm_models import SLMModel
from angvel.instrument.optics.relay import FirstOrderRelay, Iris, RelayedBeam, Telescope4f


class SimulatedSLM(SpatialLightModulator):
    """An SLM panel on a simulated bench: input beam → panel → 4f telescope with iris → DMD.

    model: the panel (e.g. ``slm_model("SDE1024")``); input_beam: the illumination;
    telescope: the 4f relay (magnification M = f2/f1); iris: the spatial filter, e.g.
    ``Iris.on_order(carrier, model.pitch_um, telescope)``; response: the panel's true gray →
    phase curve (default ``model.default_lut()``); serial: reported by :meth:`identity`;
    padding: zero-padding factor of the Fourier transform.
    Raises SlmParameterError if the response has a different number of levels than the panel.
    """

    def __init__(
        self,
        model: SLMModel,
        input_beam: InputBeam,
        telescope: Telescope4f,
        iris: Iris,
        response: PhaseLUT | None = None,
        serial: str = "SIM-0001",
        padding: float = 2.0,
    ) -> None:
        super().__init__(model)
        self._response = model.default_lut() if response is None else response
        if self._response.levels != model.levels:
            raise SlmParameterError(
                f"response LUT has {self._response.levels} levels, the {model.name} panel "
                f"{model.levels}"
            )
        self._relay = FirstOrderRelay(model, input_beam, telescope, iris, padding)
        self._serial = str(serial)
        self._beam: RelayedBeam | None = None

    @property
    def relay(self) -> FirstOrderRelay:
        """The simulated bench (input beam, telescope, iris)."""
        return self._relay

    @property
    def response(self) -> PhaseLUT:
        """The panel's true gray → phase response."""
        return self._response

    # -- hooks ----------------------------------------------------------------------------

    def _do_open(self) -> None:
        self._beam = None

    def _do_close(self) -> None:
        self._beam = None

    def _do_show(self, gray: np.ndarray) -> None:
        self._beam = self._relay.propagate(self._response.phase(gray))

    def _do_identity(self) -> SLMIdentity:
        return SLMIdentity(
            vendor=self._model.vendor, model=self._model.name, serial=self._serial, driver="simulated"
        )

    # -- optics ---------------------------------------------------------------------------

    def relayed_beam(self) -> RelayedBeam:
        """The beam behind the iris for the frame shown now.

        Raises SlmStateError if the device is closed or nothing has been shown.
        """
        self._require_open("compute the beam")
        if self._beam is None:
            raise SlmStateError(f"the {self._model.name} SLM shows no hologram yet")
        return self._beam

    def first_order_efficiency(self) -> float:
        """Power through the iris / power incident on the panel."""
        return self.relayed_beam().efficiency

    def dmd_field(self, grid: Grid) -> np.ndarray:
        """Complex field at the DMD pixel centres ([row, col]); |u|² = power per pixel for
        unit power on the panel."""
        return self.relayed_beam().dmd_field(grid)

    def dmd_intensity(self, grid: Grid) -> np.ndarray:
        """Peak-normalised intensity at the DMD pixel centres of ``grid`` ([row, col], row 0
        at the top). Raises SlmStateError if no light reaches the grid."""
        return self.relayed_beam().dmd_intensity(grid)

    def dmd_beam(self, grid: Grid) -> ImageBeam:
        """The intensity at the DMD as an ``ImageBeam`` sampled on ``grid`` (scale 1 px/px,
        beam axis at the grid centre), for ``angvel.instrument.sim``."""
        return ImageBeam(self.dmd_intensity(grid), scale=1.0, source=f"simulated {self._model.name}")
