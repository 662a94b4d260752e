"""Nested frozen dataclass configurations to TOML text and back.

A configuration is a frozen dataclass whose fields are scalars (bool, int, float, str), tuples of
scalars, or nested configuration dataclasses (written as TOML tables). ``to_toml`` writes every
field, so the text records the whole configuration; ``from_toml`` reads a text that may give only
some fields (the others keep their defaults), rejects unknown keys and wrong types with the
field's path, and lets each dataclass validate itself (``__post_init__``). Floats are written with
``repr``, which reads back to the same bits.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import types
import typing
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any, TypeVar

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10: the same parser, as a package
    import tomli as tomllib

from wbr.errors import WbrError

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar("T")


class ConfigError(WbrError, ValueError):
    """A configuration text that does not fit its dataclass (the message names the key)."""


def require(ok: bool, path: str, expected: str, found: object, error: type[Exception] = ConfigError) -> None:
    """Raise ``error("<path>: expected <expected>, found <found!r>")`` unless ``ok``: the one form
    of every configuration check's message (``path`` names the field, ``SolverConfig.feet.lock_s``)."""
    if not ok:
        raise error(f"{path}: expected {expected}, found {found!r}")


def require_bounds(
    config: object,
    path: str,
    names: Iterable[str],
    *,
    allow_zero: bool,
    finite: bool = True,
    error: type[Exception] = ConfigError,
) -> None:
    """Each field ``names`` of ``config`` is a number > 0 (>= 0 with ``allow_zero``), finite too
    with ``finite``; ``path``: the prefix of the fields' names in the messages."""
    op = ">=" if allow_zero else ">"
    expected = f"a finite value {op} 0" if finite else f"a value {op} 0"
    for name in names:
        v = getattr(config, name)
        ok = isinstance(v, (int, float)) and (not finite or math.isfinite(v)) and (v >= 0 if allow_zero else v > 0)
        require(ok, f"{path}.{name}", expected, v, error)


def numeric_fields(config: DataclassInstance) -> list[str]:
    """Names of the fields of the dataclass instance ``config`` that hold a number (not a bool), in order."""
    return [
        f.name
        for f in dataclasses.fields(config)
        if isinstance(getattr(config, f.name), (int, float)) and not isinstance(getattr(config, f.name), bool)
    ]


def _scalar(value: object, where: str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        text = repr(value)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\t", "\\t")
        return f'"{escaped}"'
    raise ConfigError(f"{where}: cannot write a {type(value).__name__} to TOML")


def to_toml(config: object) -> str:
    """TOML text of a (nested) configuration dataclass instance: scalars and tuples first, then
    one table per nested dataclass (``[feet]``, ``[a.b]``)."""
    if not dataclasses.is_dataclass(config) or isinstance(config, type):
        raise ConfigError(f"to_toml needs a dataclass instance, found {type(config).__name__}")
    lines: list[str] = []
    tables: list[tuple[str, object]] = []
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            tables.append((f.name, value))
        elif isinstance(value, tuple):
            lines.append(f"{f.name} = [{', '.join(_scalar(v, f.name) for v in value)}]")
        else:
            lines.append(f"{f.name} = {_scalar(value, f.name)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for name, sub in tables:
        out += _table(name, sub)
    return out


def _table(prefix: str, config: object) -> str:
    body = to_toml(config)
    scalars, nested = [], []
    # Re-prefix the nested tables of ``config`` (``[x]`` -> ``[prefix.x]``).
    for line in body.splitlines():
        if line.startswith("[") and line.endswith("]"):
            nested.append(f"[{prefix}.{line[1:-1]}]")
        elif nested:
            nested.append(line)
        else:
            scalars.append(line)
    text = f"\n[{prefix}]\n" + "".join(s + "\n" for s in scalars if s)
    if nested:
        text += "\n" + "\n".join(nested) + "\n"
    return text


def _convert(value: Any, hint: Any, where: str) -> Any:
    """``value`` read from TOML as the type ``hint`` (scalars, tuples, nested dataclasses)."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        errors = []
        for option in typing.get_args(hint):
            try:
                return _convert(value, option, where)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(f"{where}: expected {hint}, found {value!r}")
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, found {value!r}")
        return _build(hint, value, where)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected an array, found {value!r}")
        args = typing.get_args(hint)
        if not args or (len(args) == 2 and args[1] is Ellipsis):
            items = [args[0] if args else Any] * len(value)
        elif len(value) != len(args):
            raise ConfigError(f"{where}: expected {len(args)} values, found {value!r}")
        else:
            items = list(args)
        return tuple(_convert(v, item, f"{where}[{i}]") for i, (v, item) in enumerate(zip(value, items)))
    if hint is Any:
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, found {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, found {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, found {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, found {value!r}")
        return value
    raise ConfigError(f"{where}: unsupported field type {hint}")


def _build(cls: type[T], data: dict[str, Any], where: str) -> T:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]  # cls is a dataclass (checked by callers)
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where or cls.__name__}: unknown key(s) {unknown}; expected some of {sorted(fields)}")
    kwargs = {name: _convert(value, hints[name], f"{where}.{name}" if where else name) for name, value in data.items()}
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where or cls.__name__}: {e}") from e


def from_mapping(cls: type[T], data: dict[str, Any], source: str = "") -> T:
    """An instance of the configuration dataclass ``cls`` from ``data`` (parsed TOML or JSON: tables
    as dicts, arrays as lists); missing fields keep their defaults, ``source`` prefixes error messages."""
    if not (dataclasses.is_dataclass(cls) and isinstance(cls, type)):
        raise ConfigError(f"from_mapping needs a dataclass type, found {cls!r}")
    if not isinstance(data, dict):
        raise ConfigError(f"{source or cls.__name__}: expected a table, found {data!r}")
    if not source:
        return _build(cls, data, "")
    try:
        return _build(cls, data, "")
    except ConfigError as e:
        raise ConfigError(f"{source}: {e}") from e


def from_toml(cls: type[T], text: str, source: str = "") -> T:
    """An instance of the configuration dataclass ``cls`` from TOML ``text`` (missing fields keep
    their defaults); ``source`` (a file name) prefixes error messages."""
    if not (dataclasses.is_dataclass(cls) and isinstance(cls, type)):
        raise ConfigError(f"from_toml needs a dataclass type, found {cls!r}")
    prefix = f"{source}: " if source else ""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{prefix}not valid TOML: {e}") from e
    return from_mapping(cls, data, source)


__all__ = ["ConfigError", "from_mapping", "from_toml", "numeric_fields", "require", "require_bounds", "to_toml"]
