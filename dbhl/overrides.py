"""Dotted overrides of typed configs: `rewards.weights.zmp=2.0`, `sim.substeps=8`,
`randomization.action_delay.delay_ms=4,16`.

Each path must name an existing field (or dict key); the value is parsed to the type of the value
it replaces, and the config's own checks (__post_init__) then validate it, so a wrong key, type
or range is one DbhlError naming the path.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
from collections.abc import Iterable, Mapping
from typing import Any, TypeVar

from dbhl.errors import DbhlError

T = TypeVar("T")


def parse_overrides(items: Iterable[str]) -> dict[str, str]:
    """`["a.b=1", "c=x"]` -> {"a.b": "1", "c": "x"}."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise DbhlError(f"override {item!r}; allowed: dotted.path=value")
        out[key.strip()] = value.strip()
    return out


def apply_overrides(cfg: T, overrides: Mapping[str, Any]) -> T:
    """A copy of `cfg` with each dotted path set (values may be strings, parsed by type)."""
    for path, value in overrides.items():
        cfg = _set(cfg, path.split("."), value, path)
    return cfg


def _names(obj: Any) -> list[str]:
    if dataclasses.is_dataclass(obj):
        return [f.name for f in dataclasses.fields(obj)]
    return list(obj) if isinstance(obj, Mapping) else []


def _unknown(path: str, key: str, obj: Any) -> DbhlError:
    names = _names(obj)
    close = difflib.get_close_matches(key, names, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return DbhlError(f"unknown config key {path!r}{hint}; allowed at that level: "
                     f"{', '.join(names) or 'none'}")


def _set(obj: Any, keys: list[str], value: Any, path: str) -> Any:
    key, rest = keys[0], keys[1:]
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        if key not in _names(obj):
            raise _unknown(path, key, obj)
        current = getattr(obj, key)
        new = _set(current, rest, value, path) if rest else _parse(value, current, path)
        return dataclasses.replace(obj, **{key: new})
    if isinstance(obj, Mapping):
        if key not in obj:
            raise _unknown(path, key, obj)
        new = _set(obj[key], rest, value, path) if rest else _parse(value, obj[key], path)
        return {**obj, key: new}
    raise _unknown(path, key, obj)


def _parse(value: Any, current: Any, path: str) -> Any:
    """`value` as the type of `current` (strings from a command line are parsed)."""
    if not isinstance(value, str) or isinstance(current, str):
        return value
    text = value.strip()
    try:
        if isinstance(current, bool):
            if text.lower() in ("true", "1", "yes", "on"):
                return True
            if text.lower() in ("false", "0", "no", "off"):
                return False
            raise ValueError
        if isinstance(current, int):
            return int(text)
        if isinstance(current, float):
            return float(text)
        if isinstance(current, tuple):
            parsed = ast.literal_eval(text if text.startswith("(") else f"({text},)")
            # a tuple may change length (layer widths); entries take the current entries' type
            return tuple(type(current[0])(v) for v in parsed) if current else tuple(parsed)
        if current is None:  # an optional field: a literal, else the text itself (a name)
            if text.lower() == "none":
                return None
            try:
                return ast.literal_eval(text)
            except (ValueError, SyntaxError):
                return text
    except (ValueError, SyntaxError, TypeError):
        pass
    else:
        if not dataclasses.is_dataclass(current):
            return value
    kind = type(current).__name__
    raise DbhlError(f"{path}={value!r} is not a valid {kind} (current value {current!r})")
