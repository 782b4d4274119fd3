"""Typed config fields: YAML values checked against a struct's annotations, one-line errors.

Every error is a :class:`ConfigError` naming the field (``ddpg.batch_size``) and what was
expected. Imports no other part of the project, so learners and config can both use it.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any


class ConfigError(ValueError):
    """A config value is missing, unknown or out of range; the message names the field."""


def static(default: Any) -> Any:
    """A compile-time field of a learner struct (a size or a choice, not a pytree leaf)."""
    from flax import struct

    return struct.field(pytree_node=False, default=default)


def traced_names(cls) -> tuple[str, ...]:
    """The pytree-leaf fields of a struct (its traced hyperparameters), in order."""
    return tuple(f.name for f in dataclasses.fields(cls) if f.metadata.get("pytree_node", True))


def flag_names(cls) -> tuple[str, ...]:
    """The traced fields annotated ``bool`` (flags: bool leaves, never range-checked)."""
    hints = typing.get_type_hints(cls)
    return tuple(n for n in traced_names(cls) if hints[n] in (bool, "bool"))


def coerce(value: Any, annotation: Any, field: str) -> Any:
    """Convert a YAML value to the field's type, or raise naming the field."""
    if annotation in (int, "int"):
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ConfigError(f"{field}: expected an integer, got {value!r}")
        return value
    if annotation in (float, "float"):
        if isinstance(value, bool):
            raise ConfigError(f"{field}: expected a number, got {value!r}")
        try:
            v = float(value)  # YAML reads "1e-4" as a string
        except (TypeError, ValueError):
            raise ConfigError(f"{field}: expected a number, got {value!r}") from None
        if not math.isfinite(v):
            raise ConfigError(f"{field}: expected a finite number, got {value!r}")
        return v
    if annotation in (bool, "bool"):
        if not isinstance(value, bool):
            raise ConfigError(f"{field}: expected true or false, got {value!r}")
        return value
    if annotation in (str, "str"):
        if not isinstance(value, str):
            raise ConfigError(f"{field}: expected a string, got {value!r}")
        return value
    if annotation in (tuple, "tuple"):
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{field}: expected a list, got {value!r}")
        return tuple(value)
    if annotation in (dict, "dict"):
        if value is None:
            return {}
        if not isinstance(value, dict):
            raise ConfigError(f"{field}: expected a mapping, got {value!r}")
        return dict(value)
    raise TypeError(f"unsupported annotation {annotation!r} for {field}")


def build_kwargs(cls, data: Any, prefix: str, *, skip: tuple[str, ...] = (),
                 moved: dict[str, str] | None = None) -> dict:
    """``data`` checked against the fields of dataclass ``cls``: typed keyword arguments.

    Unknown keys raise; a key of ``moved`` names its new key. ``skip``: fields ``data`` may
    not set. Nested dataclass fields are left to the caller.
    """
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix or 'config'}: expected a mapping, got {data!r}")
    where = lambda name: f"{prefix}.{name}" if prefix else name  # noqa: E731
    for name in data:
        if moved and name in moved:
            raise ConfigError(f"{where(name)}: moved; write {moved[name]} instead")
    fields = [f.name for f in dataclasses.fields(cls) if f.name not in skip]
    unknown = sorted(set(map(str, data)) - set(fields))
    if unknown:
        raise ConfigError(f"unknown key(s) {unknown} in {prefix or 'top level'};"
                          f" expected some of {sorted(fields)}")
    hints = typing.get_type_hints(cls)
    return {name: coerce(value, hints[name], where(name)) for name, value in data.items()}


def positive(value: float, field: str, *, allow_zero: bool = False) -> None:
    """Raise unless ``value > 0`` (``>= 0`` with ``allow_zero``)."""
    if value < 0 or (value == 0 and not allow_zero):
        op = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{field}: expected a value {op}, got {value}")


def in_unit(value: float, field: str, *, open_low: bool = False, open_high: bool = False):
    """Raise unless ``value`` lies in [0, 1] (ends open as asked)."""
    low_ok = value > 0 if open_low else value >= 0
    high_ok = value < 1 if open_high else value <= 1
    if not (low_ok and high_ok):
        span = f"{'(' if open_low else '['}0, 1{')' if open_high else ']'}"
        raise ConfigError(f"{field}: expected a value in {span}, got {value}")


def choice(value: str, choices: tuple[str, ...], field: str) -> None:
    """Raise unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise ConfigError(f"{field}: expected one of {list(choices)}, got {value!r}")


def layer_sizes(value: tuple, field: str) -> None:
    """Raise unless ``value`` is two positive integers (the hidden widths)."""
    if len(value) != 2 or any(isinstance(h, bool) or not isinstance(h, int) or h <= 0
                              for h in value):
        raise ConfigError(f"{field}: expected two positive integers, got {list(value)}")


def as_arrays(tree):
    """``tree``'s traced leaves as float32 NumPy values (bool for flags), as a program gets them."""
    import jax
    import numpy as np

    def leaf(x):
        is_flag = isinstance(x, bool | np.bool_) or getattr(x, "dtype", None) == np.bool_
        return np.asarray(x, bool if is_flag else np.float32)

    return jax.tree.map(leaf, tree)
