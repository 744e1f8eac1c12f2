"""Documented, validated settings dataclasses: each option's default, help and valid choices in one place.

A settings class declares its fields with :func:`option`; :func:`check_choices` validates every
field that lists choices, and :func:`settings_from_dict` builds an instance from a plain dict (a
JSON/TOML file, :func:`read_settings_file`; a field that is itself a settings class takes a nested
table) with typed errors for unknown keys and wrong types; :func:`settings_to_dict` writes one back.
The command line is generated from the same fields (``arm_imitation.cli.options``), so no default
or help text is written twice.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
import types
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from arm_imitation.errors import ConfigError


def option(
    default: Any = dataclasses.MISSING,
    help: str = "",
    *,
    choices: Sequence[str] | None = None,
    flag: str | None = None,
    cli: bool = True,
    metavar: str | None = None,
) -> Any:
    """A dataclass field with its help text and, optionally, its valid ``choices``.

    flag: command-line spelling when it is not ``--<field-name-with-dashes>``; cli=False keeps the
    field off the command line (set only from code or a settings file).
    """
    meta = {
        "help": help,
        "choices": tuple(choices) if choices is not None else None,
        "flag": flag,
        "cli": cli,
        "metavar": metavar,
    }
    if isinstance(default, (list, dict, set)):
        raise TypeError("use an immutable default (tuple) for settings fields")
    return dataclasses.field(default=default, metadata=meta)


def check_choices(obj: Any) -> None:
    """ConfigError naming the field and listing the valid values for any field outside its choices."""
    for f in dataclasses.fields(obj):
        valid = f.metadata.get("choices")
        if valid is not None and getattr(obj, f.name) not in valid:
            raise ConfigError(f"unknown {f.name} {getattr(obj, f.name)!r}; valid: {list(valid)}")


def finite_numbers(v, n: int, positive: bool = False) -> bool:
    """``v`` is a JSON list of ``n`` finite numbers (> 0 with ``positive``; booleans are not numbers)."""
    ok = isinstance(v, list) and len(v) == n
    ok = ok and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
    return ok and (not positive or all(x > 0 for x in v))


def _coerce(name: str, hint: Any, value: Any) -> Any:
    """``value`` converted to the field type ``hint`` (ConfigError on a mismatch)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if dataclasses.is_dataclass(hint):
        return value if isinstance(value, hint) else settings_from_dict(hint, value)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _coerce(name, inner[0], value)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"setting {name!r} must be a list, got {type(value).__name__}")
        item = args[0] if args else Any
        return tuple(_coerce(name, item, v) for v in value)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"setting {name!r} must be true or false, got {value!r}")
        return value
    if hint in (int, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (hint is int and value != int(value)):
            raise ConfigError(f"setting {name!r} must be {'an integer' if hint is int else 'a number'}, got {value!r}")
        return hint(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"setting {name!r} must be a string, got {value!r}")
        return value
    if hint is Path:
        if not isinstance(value, (str, Path)):
            raise ConfigError(f"setting {name!r} must be a path string, got {value!r}")
        return Path(value)
    return value


def parse_value(cls: type, name: str, text: str) -> Any:
    """The value of field ``name`` of ``cls`` written as text ('none', 'true'/'false', numbers, paths)."""
    hint = typing.get_type_hints(cls)[name]
    low = text.strip().lower()
    if low == "none":
        value: Any = None
    elif low in ("true", "false"):
        value = low == "true"
    else:
        try:
            value = int(text) if low.lstrip("+-").isdigit() else float(text)
        except ValueError:
            value = text
    base = [a for a in typing.get_args(hint) if a is not type(None)] or [hint]
    if base[0] is str or base[0] is Path:
        value = text
    if base[0] is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    return _coerce(name, hint, value)


def settings_from_dict(cls: type, values: dict, **overrides: Any) -> Any:
    """An instance of the settings dataclass ``cls`` from ``values`` (e.g. a parsed file) and overrides.

    ConfigError for a key that is not a field (listing the valid ones) or a value of the wrong type.
    """
    if not isinstance(values, dict):
        raise ConfigError(f"settings must be a mapping of option names to values, got {type(values).__name__}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise ConfigError(f"unknown settings {unknown}; valid: {names}")
    kwargs = {k: _coerce(k, hints[k], v) for k, v in values.items()}
    return cls(**{**kwargs, **overrides})


def settings_to_dict(obj: Any) -> dict:
    """JSON-ready dict of a settings dataclass (paths as strings, tuples as lists)."""

    def plain(v):
        if isinstance(v, Path):
            return str(v)
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        if dataclasses.is_dataclass(v):
            return settings_to_dict(v)
        return v

    return {f.name: plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}


def read_settings_file(path: str | Path) -> dict:
    """The table of a ``.json`` or ``.toml`` settings file (ConfigError naming the file and the problem)."""
    path = Path(path)
    if path.suffix not in (".json", ".toml"):
        raise ConfigError(f"settings file {str(path)!r} must end in .json or .toml")
    try:
        text = path.read_text(encoding="utf-8")
        values = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except FileNotFoundError:
        raise ConfigError(f"settings file {str(path)!r} not found") from None
    except (ValueError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:  # JSONDecodeError is a ValueError
        raise ConfigError(f"settings file {str(path)!r} does not parse: {exc}") from None
    except RecursionError:
        raise ConfigError(f"settings file {str(path)!r} is nested too deeply to be a table of settings") from None
    if not isinstance(values, dict):
        raise ConfigError(f"settings file {str(path)!r} must hold a table of settings, got {type(values).__name__}")
    return values
