"""Command-line options generated from settings dataclasses (``arm_imitation.settings.option`` fields).

Each field becomes ``--field-name`` (or its declared flag) with the field's help text, its default
stated once and its choices; booleans get ``--x/--no-x``, ``tuple[T, ...]`` fields are repeatable
options (their values accumulate), fixed-size tuples take that many values, ``float | None``
accepts 'none'. A generated option that is not given is absent from the parsed namespace, so
:func:`merged_settings` layers the dataclass defaults, a ``--config`` file and the command line,
in that order, without knowing any default itself.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from pathlib import Path

from arm_imitation.settings import read_settings_file, settings_from_dict

CONFIG_HELP = (
    "JSON or TOML file of settings (as the settings.json written beside the results); options given override it"
)


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Each default stated once: none is added where the help already names it or there is none to state."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        unstated = action.default is None or action.default is False or action.default is argparse.SUPPRESS
        if "default" in text or unstated or not action.option_strings:
            return text
        return super()._get_help_string(action)


def _default_text(f: dataclasses.Field, flags: tuple[str, ...], is_bool: bool) -> str:
    if f.default is None or f.default is dataclasses.MISSING:
        return ""
    if is_bool:
        return f" (default: {flags[0] if f.default else '--no-' + flags[0][2:]})"
    value = list(f.default) if isinstance(f.default, tuple) else f.default
    return f" (default: {value})"


def _or_none(base: type):
    """argparse type of an optional int or float field: the number, or None for 'none'."""

    def parse(text: str):
        if text.lower() == "none":
            return None
        try:
            return base(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {base.__name__} or 'none', got {text!r}") from None

    return parse


_METAVARS = {int: "N", float: "X", Path: "PATH", str: "TEXT"}


def _argument(hint, f: dataclasses.Field, flags: tuple[str, ...]) -> dict:
    """argparse keyword arguments for one field of type ``hint``."""
    meta = f.metadata
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    optional = typing.get_origin(hint) in (typing.Union, types.UnionType)
    base = args[0] if optional else hint
    kw = {"dest": f.name, "default": argparse.SUPPRESS}
    kw["help"] = (meta.get("help") or f.name.replace("_", " ")) + _default_text(f, flags, base is bool)
    item = typing.get_args(base)[0] if typing.get_origin(base) is tuple else base
    metavar = meta.get("metavar") or _METAVARS.get(item)
    if metavar and meta.get("choices") is None and base is not bool:
        kw["metavar"] = f"{metavar}|none" if optional and base in (int, float) else metavar
    if base is bool:
        kw["action"] = argparse.BooleanOptionalAction
    elif typing.get_origin(base) is tuple and Ellipsis not in typing.get_args(base):
        kw.update(nargs=len(typing.get_args(base)), type=typing.get_args(base)[0])  # a fixed-size tuple
    elif typing.get_origin(base) is tuple:
        kw.update(action="append", type=typing.get_args(base)[0])
    elif optional and base in (int, float):
        kw["type"] = _or_none(base)
    else:
        kw["type"] = base
    if meta.get("choices") is not None:
        kw["choices"] = meta["choices"]
    return kw


def add_settings(parser, cls: type, skip: tuple[str, ...] = ()) -> None:
    """Add every command-line field of the settings dataclass ``cls`` (except ``skip``) to ``parser``
    (an ``ArgumentParser`` or an argument group)."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.name in skip or not f.metadata.get("cli", True):
            continue
        flags = f.metadata.get("flag") or f"--{f.name.replace('_', '-')}"
        flags = (flags,) if isinstance(flags, str) else tuple(flags)
        parser.add_argument(*flags, **_argument(hints[f.name], f, flags))


def settings_values(cls: type, args: argparse.Namespace) -> dict:
    """{field: value} of the command-line fields of ``cls`` given in ``args`` (lists become tuples)."""
    out = {}
    for f in dataclasses.fields(cls):
        if hasattr(args, f.name) and f.metadata.get("cli", True):
            value = getattr(args, f.name)
            out[f.name] = tuple(value) if isinstance(value, list) else value
    return out


def merged_settings(cls: type, args: argparse.Namespace, file_values: dict | None = None, **overrides):
    """``cls`` from its defaults, then ``file_values`` (a parsed ``--config`` table), then the options
    given in ``args``, then ``overrides``; ConfigError for unknown keys or wrong types."""
    return settings_from_dict(cls, {**(file_values or {}), **settings_values(cls, args)}, **overrides)


def config_file(args: argparse.Namespace) -> dict:
    """The table of ``--config FILE`` (empty without one)."""
    return read_settings_file(args.config) if getattr(args, "config", None) else {}


def path_type(text: str) -> Path:
    """argparse type of a path option."""
    return Path(text)
