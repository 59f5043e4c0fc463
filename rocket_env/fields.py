"""Ranged dataclass fields: a unit, an allowed range and a description on every field.

Every parameter set of the project (the rocket's :class:`~rocket_env.params.RocketParams`, the
classical controllers' gains and weights) declares its fields with :func:`ranged` and checks
them with :func:`validate_ranges` in ``__post_init__``, so a bad value fails where it is given,
with a message naming the field, the value and the allowed range.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, TypeVar

T = TypeVar("T")


def ranged(
    default: float, unit: str, low: float, high: float, doc: str, *, low_open: bool = False
) -> Any:
    """A float field with its unit, its allowed range ``[low, high]`` (``(low, high]`` with
    ``low_open``) and a one-line description, all in the field's metadata."""
    return dataclasses.field(
        default=default,
        metadata={"unit": unit, "range": (low, high), "low_open": low_open, "doc": doc},
    )


def validate_ranges(obj: Any) -> None:
    """Check every :func:`ranged` field of the dataclass instance ``obj``.

    Raises
    ------
    ValueError
        If a value is not a real number, not finite, or outside its range; the message names
        the field, the value, the range and the unit.
    """
    for f in dataclasses.fields(obj):
        if "range" not in f.metadata:
            continue
        value = getattr(obj, f.name)
        unit = f.metadata["unit"]
        low, high = f.metadata["range"]
        low_open = f.metadata["low_open"]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{f.name}={value!r} must be a number ({unit})")
        above = value > low if low_open else value >= low
        if not (math.isfinite(value) and above and value <= high):
            bracket = "(" if low_open else "["
            raise ValueError(
                f"{f.name}={value!r} is outside the allowed range {bracket}{low}, {high}] ({unit})"
            )


def check_names(cls: Any, names: Any) -> None:
    """Raise ``TypeError`` naming the ``names`` that are not fields of the dataclass ``cls``."""
    unknown = sorted(set(names) - {f.name for f in dataclasses.fields(cls)})
    if unknown:
        raise TypeError(f"unknown {cls.__name__} field(s): {', '.join(unknown)}")


def replace_fields(obj: T, **changes: Any) -> T:
    """``dataclasses.replace`` that names unknown fields in a ``TypeError``."""
    check_names(type(obj), changes)
    return dataclasses.replace(obj, **changes)  # type: ignore[type-var]
