"""Typed configuration: dataclasses with named presets and per-field overrides.

Every tunable number lives in a dataclass field with the paper's value as
default; presets (``paper``, ``quick``) are instances; users change single
fields with ``field=value`` overrides, which are type-checked and name the
field when wrong.
"""

from __future__ import annotations

from moghs.errors import MoghsError
import dataclasses
import typing
from typing import Any, Mapping


class ConfigError(MoghsError, ValueError):
    """A preset or override that does not fit the configuration."""


def _coerce(name: str, text_or_value: Any, annotation) -> Any:
    hint = annotation if isinstance(annotation, type) else None
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        if text_or_value is None or (isinstance(text_or_value, str) and text_or_value.lower() == "none"):
            if type(None) in args:
                return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(name, text_or_value, arg)
            except ConfigError:
                continue
        raise ConfigError(f"field '{name}': cannot use {text_or_value!r}")
    if hint is None:
        return text_or_value
    value = text_or_value
    try:
        if hint is bool:
            if isinstance(value, str):
                low = value.lower()
                if low in ("1", "true", "yes", "on"):
                    return True
                if low in ("0", "false", "no", "off"):
                    return False
                raise ValueError
            if isinstance(value, bool):
                return value
            raise ValueError
        if hint is int:
            if isinstance(value, bool):
                raise ValueError
            if isinstance(value, float) and not value.is_integer():
                raise ValueError
            return int(value)
        if hint is float:
            if isinstance(value, bool):
                raise ValueError
            return float(value)
        if hint is str:
            return str(value)
    except (TypeError, ValueError):
        raise ConfigError(f"field '{name}' expects {hint.__name__}, got {value!r}") from None
    return value


def with_overrides(config, overrides: Mapping[str, Any] | None):
    """A copy of ``config`` with some fields replaced (values may be strings)."""
    if not overrides:
        return config
    hints = typing.get_type_hints(type(config))
    fields = {f.name for f in dataclasses.fields(config)}
    changes = {}
    for name, value in overrides.items():
        if name not in fields:
            raise ConfigError(f"unknown field '{name}' for {type(config).__name__}; "
                              f"known fields: {', '.join(sorted(fields))}")
        changes[name] = _coerce(name, value, hints[name])
    try:
        return dataclasses.replace(config, **changes)
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc)) from None


def parse_overrides(items: list[str] | None) -> dict[str, str]:
    """``["samples=32", "horizon=8"]`` -> ``{"samples": "32", "horizon": "8"}``."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise ConfigError(f"override '{item}' must look like field=value")
        key, value = item.split("=", 1)
        out[key.strip()] = value.strip()
    return out


def as_dict(config) -> dict:
    return dataclasses.asdict(config)
