"""Errors of the regressor: bad datasets and models that do not fit the data."""

from __future__ import annotations

from angvel.instrument.errors import AngvelError, ParameterError


class DatasetError(AngvelError):
    """A training set is missing, corrupt, empty, or was made with another specification."""


class ModelError(AngvelError):
    """A model file is missing, corrupt or truncated."""


class ModelMismatchError(ModelError, ParameterError):
    """A model was trained for another feature schema or scene than the data it is given."""
