"""Typed, validated settings built from plain mappings (TOML tables, JSON objects).

A settings class is a frozen dataclass whose fields are declared with :func:`setting`,
which records the unit, a one-line description and the allowed range. :func:`from_mapping`
builds an instance from a mapping and rejects unknown keys, wrong types and out-of-range
values with an :class:`~occtrack.errors.InputError` that names the dotted key.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from typing import Any

from occtrack.errors import InputError

_MISSING = dataclasses.MISSING


def setting(
    default: Any = _MISSING,
    *,
    unit: str = "",
    doc: str = "",
    min: float | None = None,
    max: float | None = None,
    exclusive_min: bool = False,
    choices: tuple[str, ...] | None = None,
    default_factory: Any = _MISSING,
) -> Any:
    """A dataclass field with a unit, a description and a range for validation."""
    meta = {
        "unit": unit,
        "doc": doc,
        "min": min,
        "max": max,
        "exclusive_min": exclusive_min,
        "choices": choices,
    }
    if default_factory is not _MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _check_number(key: str, value: Any, want_int: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{key}: expected a number, got {type(value).__name__} {value!r}")
    if want_int and not isinstance(value, int):
        if not float(value).is_integer():
            raise InputError(f"{key}: expected an integer, got {value!r}")
        value = int(value)
    if not math.isfinite(value):
        raise InputError(f"{key}: must be finite, got {value!r}")
    return value


def _check_range(key: str, value: float, meta: Mapping[str, Any], unit: str) -> None:
    lo, hi = meta.get("min"), meta.get("max")
    suffix = f" {unit}" if unit else ""
    if lo is not None:
        if meta.get("exclusive_min") and not value > lo:
            raise InputError(f"{key}: must be > {lo}{suffix}, got {value}")
        if not meta.get("exclusive_min") and value < lo:
            raise InputError(f"{key}: must be >= {lo}{suffix}, got {value}")
    if hi is not None and value > hi:
        raise InputError(f"{key}: must be <= {hi}{suffix}, got {value}")


def _convert(key: str, value: Any, annotation: Any, meta: Mapping[str, Any]) -> Any:
    origin = typing.get_origin(annotation)
    unit = meta.get("unit", "")
    if dataclasses.is_dataclass(annotation):
        if not isinstance(value, Mapping):
            raise InputError(f"{key}: expected a table, got {type(value).__name__}")
        return from_mapping(annotation, value, key)
    if annotation is float or annotation is int:
        number = _check_number(key, value, annotation is int)
        _check_range(key, number, meta, unit)
        return float(number) if annotation is float else int(number)
    if annotation is bool:
        if not isinstance(value, bool):
            raise InputError(f"{key}: expected true or false, got {value!r}")
        return value
    if annotation is str or origin is typing.Literal:
        if not isinstance(value, str):
            raise InputError(f"{key}: expected a string, got {value!r}")
        choices = typing.get_args(annotation) if origin is typing.Literal else meta.get("choices")
        if choices and value not in choices:
            raise InputError(f"{key}: must be one of {', '.join(choices)}; got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(annotation)
        if not isinstance(value, (list, tuple)):
            raise InputError(f"{key}: expected a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            item_types = [args[0]] * len(value)
        else:
            item_types = list(args)
            if len(value) != len(item_types):
                raise InputError(f"{key}: expected {len(item_types)} items, got {len(value)}")
        return tuple(
            _convert(f"{key}[{index}]", item, item_type, meta)
            for index, (item, item_type) in enumerate(zip(value, item_types, strict=True))
        )
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        if value is None:
            return None
        return _convert(key, value, args[0], meta)
    raise TypeError(f"{key}: unsupported annotation {annotation!r}")  # a bug in occtrack, not input


def from_mapping(cls: type, mapping: Mapping[str, Any], prefix: str = "") -> Any:
    """Build the settings dataclass ``cls`` from ``mapping``; keys are checked strictly."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(mapping) - set(fields))
    if unknown:
        where = f"{prefix}." if prefix else ""
        raise InputError(f"{where}{unknown[0]}: unknown key (allowed here: {', '.join(sorted(fields))})")
    kwargs = {}
    for name, field in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name in mapping:
            kwargs[name] = _convert(key, mapping[name], hints[name], field.metadata)
        elif field.default is _MISSING and field.default_factory is _MISSING:
            raise InputError(f"{key}: required key is missing")
    try:
        return cls(**kwargs)
    except InputError:
        raise
    except ValueError as exc:  # cross-field checks in __post_init__ start with the field name
        raise InputError(f"{prefix}.{exc}" if prefix else str(exc)) from None


def describe(cls: type, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """Rows ``(key, default, unit, doc)`` documenting every setting of ``cls``, nested included."""
    rows = []
    hints = typing.get_type_hints(cls)
    for field in dataclasses.fields(cls):
        key = f"{prefix}.{field.name}" if prefix else field.name
        annotation = hints[field.name]
        if dataclasses.is_dataclass(annotation):
            rows.extend(describe(annotation, key))
            continue
        if field.default is None:
            default = "(unset)"
        elif field.default is not _MISSING:
            default = repr(field.default)
        elif field.default_factory is not _MISSING:
            default = repr(field.default_factory())
        else:
            default = "(required)"
        rows.append((key, default, field.metadata.get("unit", ""), field.metadata.get("doc", "")))
    return rows


def to_mapping(settings: Any) -> dict[str, Any]:
    """Plain nested dict of a settings dataclass (tuples become lists), for JSON and TOML."""

    def plain(value: Any) -> Any:
        if dataclasses.is_dataclass(value):  # unset optional keys (None) are left out, as in a file
            fields = dataclasses.fields(value)
            return {f.name: plain(getattr(value, f.name)) for f in fields if getattr(value, f.name) is not None}
        if isinstance(value, tuple):
            return [plain(v) for v in value]
        return value

    return plain(settings)
