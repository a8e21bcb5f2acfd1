"""Input checks shared by the public API: each raises :class:`ParameterError` naming the value.

Nothing here clamps or repairs a value; a bad value is refused with a message.
"""

from __future__ import annotations

import argparse
import math
import numbers
from typing import Any

from angvel.instrument.errors import ParameterError


def finite_float(name: str, value: Any) -> float:
    """Return ``value`` as a float, or raise ParameterError if it is not a finite real number."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParameterError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(f"{name} must be finite, got {value!r}")
    return v


def positive_float(name: str, value: Any) -> float:
    """Return ``value`` as a float > 0, or raise ParameterError."""
    v = finite_float(name, value)
    if v <= 0.0:
        raise ParameterError(f"{name} must be > 0, got {value!r}")
    return v


def nonnegative_float(name: str, value: Any) -> float:
    """Return ``value`` as a float ≥ 0, or raise ParameterError."""
    v = finite_float(name, value)
    if v < 0.0:
        raise ParameterError(f"{name} must be >= 0, got {value!r}")
    return v


def integer(name: str, value: Any) -> int:
    """Return ``value`` as an int; a float with a fractional part or a bool is refused."""
    if isinstance(value, bool):
        raise ParameterError(f"{name} must be an integer, got {value!r}")
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real) and math.isfinite(float(value)) and float(value).is_integer():
        return int(float(value))
    raise ParameterError(f"{name} must be an integer, got {value!r}")


def value_range(name: str, value: Any) -> tuple[float, float]:
    """Return a ``(low, high)`` pair of finite floats with low ≤ high, or raise ParameterError."""
    try:
        low, high = value
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a [low, high] pair, got {value!r}") from None
    lo = finite_float(f"{name}[0]", low)
    hi = finite_float(f"{name}[1]", high)
    if lo > hi:
        raise ParameterError(f"{name} must have low <= high, got {value!r}")
    return lo, hi


def finite_float_arg(text: str) -> float:
    """argparse type: a finite float, else an ArgumentTypeError quoting the text."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value
