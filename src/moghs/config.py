"""Typed configuration: dataclasses with named presets and per-field overrides.

Every tunable number lives in a dataclass field with the paper's value as
default; presets (``paper``, ``fast``, ``quick``, ``tiny``) are instances; users change single
fields with ``field=value`` overrides, which are type-checked and name the
field when wrong.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, Mapping

from moghs.errors import MoghsError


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
    if origin is tuple and args == (float, Ellipsis):  # e.g. weight=0.5,0.5
        parts = text_or_value.split(",") if isinstance(text_or_value, str) else text_or_value
        try:
            if isinstance(parts, (str, bytes)) or any(isinstance(x, bool) for x in parts):
                raise TypeError
            return tuple(float(x) for x in parts)
        except (TypeError, ValueError):
            raise ConfigError(f"field '{name}' expects numbers separated by commas, "
                              f"got {text_or_value!r}") from None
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


class ParallelismWarning(UserWarning):
    """A thread or worker count above the machine's cores was lowered to the core count."""


def check_parallelism(name: str, n: int) -> int:
    """The thread or worker count to use for a requested ``n`` (0 means all cores).

    Negative counts are errors. Counts above ``os.cpu_count()`` are lowered to
    it with a :class:`ParallelismWarning` rather than refused: more threads than
    cores never runs faster, ``--threads 100000`` exhausted the process table,
    and a setting saved on a larger machine should still run (a little
    differently sized) when a run is resumed on a smaller one. 0 is returned
    as 0, so that "all cores" still means the cores of the machine that runs it.
    """
    import os
    import warnings
    whole = _whole(n)
    if whole is None:
        raise ConfigError(f"{name} must be a whole number (0 for all cores), got {n!r}")
    n = whole
    if n < 0:
        raise ConfigError(f"{name} must be 0 (all cores) or more, got {n}")
    cores = os.cpu_count() or 1
    if n > cores:
        warnings.warn(f"{name} {n} is more than the {cores} cores of this machine; using {cores}",
                      ParallelismWarning, stacklevel=2)
        return cores
    return n


# numpy's SeedSequence takes any non-negative integer, torch.manual_seed no more
# than 64 bits; the signed 64-bit range also fits every integer column and
# int64 array a seed may end up in. The same bound as search's MAX_SEED.
SEED_MAX = 2**63 - 1


def check_seed(name: str, value: int) -> int:
    """A random seed: a whole number from 0 to :data:`SEED_MAX`, returned unchanged.

    Negative seeds made numpy raise deep inside the planner, and seeds past 64
    bits overflow torch; both are the user's input, so they are refused up
    front with the range.
    """
    whole = _whole(value)
    if whole is None or not 0 <= whole <= SEED_MAX:
        raise ConfigError(f"{name} must be a whole number from 0 to {SEED_MAX} (2**63 - 1), "
                          f"got {value!r}")
    return whole


def _whole(value) -> int | None:
    """``value`` as a Python int if it is an integer (numpy's included, bool not), else None."""
    import operator
    if isinstance(value, bool):
        return None
    try:
        return operator.index(value)
    except TypeError:
        return None
