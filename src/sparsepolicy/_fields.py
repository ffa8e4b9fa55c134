"""One way to declare and validate the frozen config dataclasses (TrainConfig and every
algorithm's section): each field with its help as metadata (:func:`option`), then each field's
type from its annotation and its allowed range, with errors that name the field.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

__all__ = ["Rule", "check_fields", "option"]

#: A field's rule: a predicate on its (type-checked) value and the allowed range in words.
Rule = tuple[Callable[[Any], bool], str]


def option(default: Any, help: str, **metadata: Any) -> Any:
    """A config field: its default, and its help as ``metadata["help"]``, one sentence of what
    it changes (``train --help`` shows it), with any other ``metadata`` (``group``).

    Args:
        default: The field's default.
        help: One sentence; details go in the field's docstring.
        **metadata: More of the field's metadata.
    """
    return dataclasses.field(default=default, metadata={"help": help, **metadata})


def check_fields(obj: Any, prefix: str = "", rules: Mapping[str, Rule] | None = None) -> None:
    """Check every field of the dataclass instance ``obj`` against its annotation, then
    ``rules``.

    Integers must be integers (not bools, not ``1.5`` or ``"4"``), floats finite numbers,
    strings strings, ``tuple[int, ...]`` tuples of integers; ``X | None`` allows ``None``;
    a dataclass-typed field must hold that dataclass.

    Args:
        obj: A dataclass instance.
        prefix: Put before field names in messages (``"td3."``).
        rules: ``{field: (predicate, allowed)}`` checked after the types.

    Raises:
        ValueError: naming the first bad field, what it must be and what it got.
    """
    hints = typing.get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        ok, allowed = _matches(value, hints[f.name])
        if not ok:
            raise ValueError(f"{prefix}{f.name} must be {allowed}; got {value!r}")
    for name, (predicate, allowed) in (rules or {}).items():
        if not predicate(getattr(obj, name)):
            raise ValueError(f"{prefix}{name} must be {allowed}; got {getattr(obj, name)!r}")


def _matches(value: Any, annotation: Any) -> tuple[bool, str]:
    """Whether ``value`` is of ``annotation``, and the annotation in words."""
    if isinstance(annotation, types.UnionType) or typing.get_origin(annotation) is typing.Union:
        options = [a for a in typing.get_args(annotation) if a is not type(None)]
        if value is None and len(options) < len(typing.get_args(annotation)):
            return True, ""
        results = [_matches(value, a) for a in options]
        words = " or ".join(w for _, w in results) + " or None"
        return any(ok for ok, _ in results), words
    if annotation is bool:
        return isinstance(value, (bool, np.bool_)), "true or false"
    if annotation is int:
        return _is_int(value), "an integer"
    if annotation is float:
        number = _is_int(value) or isinstance(value, (float, np.floating))
        return number and math.isfinite(value), "a finite number"
    if annotation is str:
        return isinstance(value, str), "a string"
    if typing.get_origin(annotation) is tuple:
        return (
            isinstance(value, tuple) and all(_is_int(v) for v in value),
            "a list of integers",
        )
    if dataclasses.is_dataclass(annotation):
        return isinstance(value, annotation), f"a {annotation.__name__}"
    raise TypeError(f"no check for annotation {annotation!r}")  # a new field type: add one


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
