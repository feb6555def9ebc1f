"""Strict YAML loading for typed dataclasses.

``yaml_load_typed`` refuses unknown keys but names neither their path nor a
likely intended key; :func:`check_keys` does both before typed loading.
"""

import dataclasses as dc
import difflib
import typing
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_load_typed

from softarm_drake.errors import InputError


def check_keys(data, schema, path: str = "", what: str = "scenario") -> None:
    """Raise InputError naming the first key of ``data`` unknown to ``schema``."""
    args = typing.get_args(schema)
    if type(None) in args and len(args) == 2:  # Optional[X]
        schema = args[0] if args[1] is type(None) else args[1]
    if isinstance(data, list):
        args = typing.get_args(schema)
        if args:
            for i, item in enumerate(data):
                check_keys(item, args[0], f"{path}[{i}]", what)
        return
    if not dc.is_dataclass(schema) or not isinstance(data, dict):
        return
    hints = typing.get_type_hints(schema)
    names = [f.name for f in dc.fields(schema)]
    for key, value in data.items():
        where = f"{path}.{key}" if path else str(key)
        if key not in names:
            close = difflib.get_close_matches(str(key), names, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise InputError(f"unknown {what} key '{where}'{hint} (known: {', '.join(names)})")
        check_keys(value, hints[key], where, what)


def read_yaml_mapping(path: Path, what: str) -> dict:
    """The YAML mapping in ``path`` (InputError if missing or malformed)."""
    if not path.is_file():
        raise InputError(f"{what} file not found: {path}")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: not valid YAML: {exc}") from exc
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise InputError(f"{path}: the top level must be a mapping of {what} keys")
    return raw


def load_typed(path: Path, schema, raw: dict, what: str = "scenario"):
    """Check keys of ``raw`` then load ``path`` as ``schema``."""
    check_keys(raw, schema, "", what)
    try:
        return yaml_load_typed(schema=schema, filename=str(path))
    except (RuntimeError, ValueError, TypeError, AssertionError) as exc:
        raise InputError(f"{path}: {exc}") from exc
