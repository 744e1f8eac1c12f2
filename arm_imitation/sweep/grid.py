"""Grid files: a sweep's configuration as TOML or JSON (the keys are those of the study it runs)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

from arm_imitation.errors import ConfigError


def read_grid(path: str | Path) -> dict:
    """The mapping in ``path`` (.toml or .json); ConfigError naming the file on any problem."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read grid file {str(path)!r}: {exc}") from None
    try:
        data = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ConfigError(f"grid file {str(path)!r} is not valid {path.suffix[1:] or 'JSON'}: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"grid file {str(path)!r} must hold a mapping of keys to values")
    return data
