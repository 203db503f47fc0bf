"""TOML file -> nested, typed dataclasses (the configs of ``python -m train avoid-pipeline``).

Each table of the file fills the dataclass field of the same name; a key the dataclass has no
field for is refused with a message naming the key, its table and the fields that exist, so a
typo never silently falls back to a default. Values are checked against the field's type
(int, float, str, bool, ``Literal`` choices, ``Optional`` of these, nested dataclasses);
an int is accepted for a float field.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import types
import typing
from pathlib import Path
from typing import Any, Sequence, TypeVar

C = TypeVar("C")


class ConfigError(ValueError):
    """A config file that does not match its dataclasses; the message names the key and the fix."""


def _check(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        if len(inner) != 1:
            raise TypeError(f"{where}: unsupported union {tp!r}")
        return _check(value, inner[0], where)
    if origin is typing.Literal:
        if value not in typing.get_args(tp):
            raise ConfigError(f"{where} = {value!r}: choose one of {', '.join(map(repr, typing.get_args(tp)))}")
        return value
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table [{where}], got {type(value).__name__}")
        return from_dict(tp, value, where)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} = {value!r}: expected a number")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} = {value!r}: expected an integer")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} = {value!r}: expected true or false")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {value!r}: expected a string")
        return value
    raise TypeError(f"{where}: unsupported config field type {tp!r}")


def from_dict(cls: type[C], data: dict[str, Any], where: str = "") -> C:
    """An instance of the dataclass ``cls`` from ``data``; missing keys keep their defaults,
    unknown keys raise :class:`ConfigError` naming them."""
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(data) - set(names))
    if unknown:
        table = f"[{where}]" if where else "the top level"
        raise ConfigError(f"unknown key {unknown[0]!r} in {table} ({'.'.join(filter(None, [where, unknown[0]]))}): "
                          f"the keys there are {', '.join(names)}")
    kwargs = {k: _check(v, hints[k], f"{where}.{k}" if where else k) for k, v in data.items()}
    return cls(**kwargs)


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """``data`` with each ``"table.key=VALUE"`` of ``overrides`` set (VALUE read as a TOML value, else
    as a bare string: ``imitation.algo=dqn``, ``rl.decisions=2000``); the result is checked like the
    file, so a misspelt key is an error naming it."""
    import tomllib

    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    for item in overrides:
        key, sep, text = item.partition("=")
        path = [k.strip() for k in key.split(".")]
        if not sep or not all(path):
            raise ConfigError(f"override {item!r}: write it as table.key=value (e.g. imitation.algo=dqn)")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        node = out
        for k in path[:-1]:
            child = node.get(k, {})
            if not isinstance(child, dict):
                raise ConfigError(f"override {item!r}: {k} is a value, not a table")
            node[k] = child = dict(child)
            node = child
        node[path[-1]] = value
    return out


def load(cls: type[C], path: Path, overrides: Sequence[str] = ()) -> C:
    """Parse the TOML file ``path`` into ``cls``, with ``overrides`` (see :func:`apply_overrides`) on top."""
    try:
        import tomllib
    except ModuleNotFoundError as exc:  # Python < 3.11
        raise RuntimeError("reading TOML configs needs Python >= 3.11 (tomllib)") from exc
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"{path}: no such config file (the committed ones are in train/configs/)")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from exc
    try:
        return from_dict(cls, apply_overrides(data, overrides))
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def to_dict(cfg: Any) -> dict[str, Any]:
    """The nested plain dict of a config dataclass (what the card records)."""
    return dataclasses.asdict(cfg)


def digest(obj: Any) -> str:
    """sha256 of the canonical JSON of ``obj`` (a dict of configs and other digests)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()
