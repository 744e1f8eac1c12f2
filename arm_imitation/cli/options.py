"""Command-line options generated from settings dataclasses (``arm_imitation.settings.option`` fields).

Each field becomes ``--field-name`` (or its declared flag) with the field's default, help text and
choices; booleans get ``--x/--no-x``, tuples are repeatable options, ``float | None`` accepts 'none'.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from pathlib import Path


def _number_or_none(text: str) -> float | None:
    if text.lower() == "none":
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'none', got {text!r}") from None


def _argument(hint, f: dataclasses.Field) -> dict:
    """argparse keyword arguments for one field of type ``hint``."""
    meta = f.metadata
    kw = {"dest": f.name, "default": f.default, "help": meta.get("help") or None}
    if meta.get("metavar"):
        kw["metavar"] = meta["metavar"]
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    optional = typing.get_origin(hint) in (typing.Union, types.UnionType)
    base = args[0] if optional else hint
    if base is bool:
        kw["action"] = argparse.BooleanOptionalAction
    elif typing.get_origin(base) is tuple:
        kw.update(action="append", type=typing.get_args(base)[0], default=None)
    elif optional and base is float:
        kw["type"] = _number_or_none
    else:
        kw["type"] = base
    if meta.get("choices") is not None:
        kw["choices"] = meta["choices"]
    return kw


def add_settings(parser: argparse.ArgumentParser, cls: type, skip: tuple[str, ...] = ()) -> None:
    """Add every command-line field of the settings dataclass ``cls`` (except ``skip``) to ``parser``."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.name in skip or not f.metadata.get("cli", True):
            continue
        flags = f.metadata.get("flag") or f"--{f.name.replace('_', '-')}"
        flags = (flags,) if isinstance(flags, str) else tuple(flags)
        parser.add_argument(*flags, **_argument(hints[f.name], f))


def settings_values(cls: type, args: argparse.Namespace) -> dict:
    """{field: value} of the command-line fields of ``cls`` found in ``args`` (lists become tuples)."""
    out = {}
    for f in dataclasses.fields(cls):
        if hasattr(args, f.name) and f.metadata.get("cli", True):
            value = getattr(args, f.name)
            out[f.name] = tuple(value) if isinstance(value, list) else value
    return out


def path_type(text: str) -> Path:
    """argparse type of a path option."""
    return Path(text)
