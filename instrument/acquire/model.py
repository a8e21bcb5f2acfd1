"""Choosing the Ω regressor for the live path by name.

Only ``"none"`` exists until :mod:`instrument.regress` lands: no predictor, results stop
after the fit. The regressor is wired in :func:`load_predictor` (one place), so the rig
validation (:data:`MODEL_NAMES`), ``measure --model`` and the daemon all follow.
"""

from __future__ import annotations

from instrument.acquire.results import OmegaPredictor
from instrument.errors import ParameterError

#: Model names the live path accepts.
MODEL_NAMES: tuple[str, ...] = ("none",)


def load_predictor(name: str) -> OmegaPredictor | None:
    """The predictor called ``name`` (None for ``"none"``). Raises ParameterError listing the
    known names."""
    if name == "none":
        return None
    raise ParameterError(f"unknown model {name!r}; available: {', '.join(MODEL_NAMES)}")
