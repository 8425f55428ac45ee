"""Typed, frozen, nested configuration loaded from YAML.

Every config in formation_bridge (scenarios, sensor profiles, airframe envelopes, presets) is
a frozen dataclass. :func:`from_dict` builds one from plain YAML data, checking every key
against the dataclass's type hints:

- unknown keys, missing keys and wrong types are rejected;
- floats must be finite (YAML's ``.nan``/``.inf`` never get through);
- :class:`Interval` fields accept a number (fixed) or ``[lo, hi]`` (sampled uniformly);
- a dataclass's ``__post_init__`` may raise :class:`FieldError` for impossible values.

All failures become one :class:`~formation_bridge.errors.InputError` naming the file, the
dotted key (``leader.program[2].turn_radius_m``) and the problem.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any, Literal, NamedTuple, TypeVar, Union

import numpy as np
import yaml

from formation_bridge.errors import InputError

T = TypeVar("T")


class FieldError(ValueError):
    """Raised inside ``__post_init__`` for an impossible value; ``key`` is relative."""

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        self.message = message
        super().__init__(f"{key}: {message}")


class Interval(NamedTuple):
    """A closed interval ``[lo, hi]``; ``lo == hi`` for a fixed value. YAML: ``5`` or ``[2, 8]``."""

    lo: float
    hi: float

    @property
    def fixed(self) -> bool:
        return self.lo == self.hi

    def sample(self, rng: np.random.Generator, size: int | tuple[int, ...] | None = None) -> Any:
        """Uniform sample. A fixed interval draws nothing from ``rng`` (keeps streams aligned)."""
        if self.fixed:
            return self.lo if size is None else np.full(size, self.lo, dtype=float)
        return rng.uniform(self.lo, self.hi, size)

    def contains(self, x: float) -> bool:
        return self.lo <= x <= self.hi


def _join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _convert(value: Any, tp: Any, path: str) -> Any:
    """Convert YAML data ``value`` to annotation ``tp``; raise FieldError(path, ...) if impossible."""
    if tp is Any:
        return value
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        return _convert_union(value, typing.get_args(tp), path)
    if origin is Literal:
        return _convert_literal(value, typing.get_args(tp), path)
    if tp is Interval:
        return _convert_interval(value, path)
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, _path=path)
    if origin is dict:
        return _convert_dict(value, typing.get_args(tp), path)
    if origin is tuple:
        return _convert_tuple(value, typing.get_args(tp), path)
    if tp in _SCALARS:
        return _SCALARS[tp](value, path)
    raise TypeError(f"config.py cannot convert to {_type_name(tp)} at {path}")


def _convert_union(value: Any, args: tuple, path: str) -> Any:
    if value is None and type(None) in args:
        return None
    if isinstance(value, dict):
        # A mapping can only mean the dataclass member: report its own errors directly.
        for arg in args:
            if dataclasses.is_dataclass(arg):
                return from_dict(arg, value, _path=path)
    errors = []
    for arg in args:
        if arg is type(None):
            continue
        try:
            return _convert(value, arg, path)
        except FieldError as err:
            errors.append(err.message)
    raise FieldError(path, " or ".join(dict.fromkeys(errors)))


def _convert_literal(value: Any, args: tuple, path: str) -> Any:
    if value not in args:
        choices = ", ".join(repr(a) for a in args)
        raise FieldError(path, f"must be one of {choices} (got {value!r})")
    return value


def _convert_interval(value: Any, path: str) -> Interval:
    if not isinstance(value, (list, tuple)):
        x = _convert(value, float, path)
        return Interval(x, x)
    if len(value) != 2:
        raise FieldError(path, f"an interval is [lo, hi] (got {len(value)} items)")
    lo = _convert(value[0], float, _join(path, 0))
    hi = _convert(value[1], float, _join(path, 1))
    if lo > hi:
        raise FieldError(path, f"interval [lo, hi] needs lo <= hi (got [{lo}, {hi}])")
    return Interval(lo, hi)


def _convert_dict(value: Any, args: tuple, path: str) -> dict:
    if not isinstance(value, dict):
        raise FieldError(path, f"must be a mapping (got {type(value).__name__})")
    key_type, value_type = args or (str, Any)
    return {_convert(k, key_type, path): _convert(v, value_type, _join(path, str(k))) for k, v in value.items()}


def _convert_tuple(value: Any, args: tuple, path: str) -> tuple:
    if not isinstance(value, (list, tuple)):
        raise FieldError(path, f"must be a list (got {type(value).__name__})")
    if len(args) == 2 and args[1] is Ellipsis:
        return tuple(_convert(v, args[0], _join(path, i)) for i, v in enumerate(value))
    if len(value) != len(args):
        raise FieldError(path, f"must have {len(args)} items (got {len(value)})")
    return tuple(_convert(v, a, _join(path, i)) for i, (v, a) in enumerate(zip(value, args, strict=True)))


def _to_bool(value: Any, path: str) -> bool:
    if not isinstance(value, bool):
        raise FieldError(path, f"must be true or false (got {value!r})")
    return value


def _to_int(value: Any, path: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise FieldError(path, f"must be an integer (got {value!r})")
    return value


def _to_float(value: Any, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise FieldError(path, f"must be a number (got {value!r})")
    x = float(value)
    if not math.isfinite(x):
        raise FieldError(path, f"must be finite (got {value!r})")
    return x


def _to_str(value: Any, path: str) -> str:
    if not isinstance(value, str):
        raise FieldError(path, f"must be a string (got {value!r})")
    return value


_SCALARS = {bool: _to_bool, int: _to_int, float: _to_float, str: _to_str}
"""The YAML scalars a config field may be, each with its check."""


def from_dict(cls: type[T], data: Any, *, source: str = "", _path: str = "") -> T:
    """Build dataclass ``cls`` from YAML data; raises InputError(source, key, message).

    Called recursively with ``_path`` for nested dataclasses (then FieldError propagates and
    the outermost call turns it into an InputError).
    """
    try:
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise FieldError(_path, f"must be a mapping (got {type(data).__name__})")
        hints = typing.get_type_hints(cls)
        fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
        for key in data:
            if key not in fields:
                known = ", ".join(sorted(fields))
                raise FieldError(_join(_path, str(key)), f"unknown key (known: {known})")
        kwargs = {}
        for name, f in fields.items():
            if name in data:
                kwargs[name] = _convert(data[name], hints[name], _join(_path, name))
            elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise FieldError(_join(_path, name), "missing")
        try:
            return cls(**kwargs)
        except FieldError as err:
            raise FieldError(_join(_path, err.key) if err.key else _path, err.message) from None
    except FieldError as err:
        if _path:
            raise
        raise InputError(err.message, source=source, key=err.key) from None


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file; a missing or unparsable file is an InputError naming it."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("no such file", source=str(p)) from None
    except IsADirectoryError:
        raise InputError("is a directory, not a YAML file", source=str(p)) from None
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"cannot read ({err.__class__.__name__})", source=str(p)) from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(err, "problem", None) or "not valid YAML"
        raise InputError(f"{where}{problem}", source=str(p)) from None


def load_yaml(cls: type[T], path: str | Path) -> T:
    """Read ``path`` and build ``cls`` from it."""
    return from_dict(cls, read_yaml(path), source=str(path))


def to_dict(obj: Any) -> Any:
    """Plain YAML/JSON-ready data from a config dataclass (inverse of :func:`from_dict`)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Interval):
        return obj.lo if obj.fixed else [obj.lo, obj.hi]
    if isinstance(obj, tuple):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def require(condition: bool, key: str, message: str) -> None:
    """Raise FieldError(key, message) unless ``condition``: a one-liner for ``__post_init__``."""
    if not condition:
        raise FieldError(key, message)


def merge_dicts(base: dict, override: dict) -> dict:
    """Deep merge of plain YAML data: mappings merge key by key, anything else in ``override`` wins."""
    out = dict(base)
    for k, v in override.items():
        out[k] = merge_dicts(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out
