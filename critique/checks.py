"""Argument checks shared by the learning code (objectives, optimisers).

A value of the wrong type is a ``TypeError`` and a value out of range a
``ValueError``; both messages name the argument and say what was received.
Numpy scalars count as numbers; ``bool`` does not (``True`` is not a weight or a
tolerance, and a misplaced flag should not pass as one).
"""

from __future__ import annotations

import math
import numbers
from typing import Any, TypeVar, cast

import numpy as np

__all__ = ["finite", "instance", "integer", "kind", "nonnegative", "positive_int", "real"]

T = TypeVar("T")


def real(name: str, value: Any) -> float:
    """``value`` as a float if it is a real number (not a bool); else ``TypeError``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number; got {type(value).__name__}")
    return float(value)


def nonnegative(name: str, value: Any) -> float:
    """``value`` as a float if it is a finite real number ``>= 0``."""
    x = real(name, value)
    if not (math.isfinite(x) and x >= 0):
        raise ValueError(f"{name} must be a finite number >= 0; got {value}")
    return x


def finite(name: str, value: Any, low: float = -math.inf, high: float = math.inf) -> float:
    """``value`` as a float if it is a finite real number in ``[low, high]``."""
    x = real(name, value)
    if not (math.isfinite(x) and low <= x <= high):
        raise ValueError(f"{name} must be a finite number in [{low}, {high}]; got {value!r}")
    return x


def integer(name: str, value: Any, low: int = 0, high: int | None = None) -> int:
    """``value`` as an int if it is an integer (numpy's too; not a bool) in ``[low, high]``
    (no upper bound for ``None``); else ``ValueError`` naming ``name`` and the range."""
    if (isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral)
            or int(value) < low or (high is not None and int(value) > high)):
        bound = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ValueError(f"{name} must be an integer {bound}; got {value!r}")
    return int(value)


def positive_int(name: str, value: Any) -> int:
    """``value`` as an int if it is an integer (not a bool) ``>= 1``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer; got {type(value).__name__}")
    if value < 1:
        raise ValueError(f"{name} must be an integer >= 1; got {value}")
    return int(value)


def instance(name: str, value: Any, cls: type[T], *, optional: bool = False) -> T:
    """``value`` if it is a ``cls`` (or ``None`` when ``optional``); else ``TypeError``."""
    if not isinstance(value, cls) and not (optional and value is None):
        raise TypeError(f"{name} must be a {cls.__name__}{' or None' if optional else ''}; "
                        f"got {type(value).__name__}")
    return cast(T, value)


def kind(value: Any) -> str:
    """What ``value`` is, for an error message: its type's name, or for a class "the
    class X (pass an instance)"."""
    if isinstance(value, type):
        return f"the class {value.__name__} (pass an instance)"
    return type(value).__name__
