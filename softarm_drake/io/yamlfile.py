"""Reading a YAML file whose top level is a mapping: scenarios, scenes,
camera files, board poses (one reader, one set of messages)."""

from pathlib import Path

import yaml

from softarm_drake.errors import InputError


def read_yaml_mapping(path: Path, what: str) -> dict:
    """The YAML mapping in ``path`` (InputError if missing or malformed;
    ``what`` names the kind of file in the messages)."""
    path = Path(path)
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
