"""Strict YAML loading for typed configuration (dataclasses, and Drake's own
config structs such as ``SimulatorConfig``).

``yaml_load_typed`` refuses unknown keys but names neither their path nor a
likely intended key; :func:`check_keys` does both before typed loading.
"""

import dataclasses as dc
import difflib
import typing
from pathlib import Path

from pydrake.common.yaml import yaml_load_typed

from softarm_drake.errors import InputError
from softarm_drake.io.yamlfile import Tagged, dump_yaml, load_yaml_text, read_yaml_mapping


def _fields(schema) -> dict | None:
    """{name: type} of a dataclass or a Drake config struct (None otherwise)."""
    if dc.is_dataclass(schema):
        return typing.get_type_hints(schema)
    drake_fields = getattr(schema, "__fields__", None)  # pydrake's DefAttributesUsingSerialize
    if isinstance(drake_fields, tuple):
        return {f.name: f.type for f in drake_fields}
    return None


def _variants(schema) -> list:
    """The dataclasses of a Union of dataclasses (``A | B``), else []."""
    args = [a for a in typing.get_args(schema) if a is not type(None)]
    if len(args) > 1 and all(dc.is_dataclass(a) for a in args):
        return args
    return []


def _optional(schema):
    """X of ``X | None``; ``schema`` otherwise."""
    args = typing.get_args(schema)
    if type(None) in args and len(args) == 2:
        return args[0] if args[1] is type(None) else args[1]
    return schema


def check_keys(data, schema, path: str = "", what: str = "scenario", moved=None) -> None:
    """Raise InputError naming the first key of ``data`` unknown to ``schema``
    (with the closest known key, or where a key in ``moved`` went)."""
    schema = _optional(schema)
    variants = _variants(schema)
    if variants:  # a typed variant: the YAML tag names the dataclass (untagged: the first)
        known = ", ".join(f"!{v.__name__}" for v in variants)
        if data is None and type(None) in typing.get_args(schema):
            return
        if not isinstance(data, dict):
            raise InputError(
                f"{what} key '{path}' is a tagged variant, one of {known} (e.g. "
                f"{path.rsplit('.', 1)[-1]}: !{variants[0].__name__} {{}}), not {data!r}"
            )
        tag = data.tag[1:] if isinstance(data, Tagged) else variants[0].__name__
        chosen = next((v for v in variants if v.__name__ == tag), None)
        if chosen is None:
            raise InputError(f"{what} key '{path}': unknown variant !{tag} (one of {known})")
        check_keys(dict(data) if isinstance(data, dict) else data, chosen, path, what, moved)
        return
    if isinstance(data, list):
        args = typing.get_args(schema)
        if args:
            for i, item in enumerate(data):
                check_keys(item, args[0], f"{path}[{i}]", what, moved)
        return
    hints = _fields(schema)
    if hints is None or not isinstance(data, dict) or isinstance(data, Tagged):
        return  # a tagged variant (e.g. !Rpy) is checked by Drake's loader
    names = list(hints)
    for key, value in data.items():
        where = f"{path}.{key}" if path else str(key)
        if key not in names:
            if moved and where in moved:
                raise InputError(f"{what} key '{where}' has moved: it is now '{moved[where]}'")
            close = difflib.get_close_matches(str(key), names, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            known = f"known: {', '.join(names)}" if names else f"!{schema.__name__} takes no keys"
            raise InputError(f"unknown {what} key '{where}'{hint} ({known})")
        check_keys(value, hints[key], where, what, moved)


def tag_like(data, schema, base):
    """``data`` (an override mapping layered over ``base``, an instance of
    ``schema``) with every untagged mapping of a typed variant tagged as the
    variant it lays over. Drake's loader reads an untagged variant as the
    first kind and so would replace, say, a rendered camera by a kinematic
    one when an override only changes its period; here an untagged override
    keeps the kind of what it changes, and a tag still switches the kind."""
    hints = _fields(_optional(schema))
    if hints is None or base is None or not isinstance(data, dict):
        return data
    out = Tagged(data.tag, dict(data)) if isinstance(data, Tagged) else dict(data)
    for key, value in data.items():
        if key not in hints or not isinstance(value, dict):
            continue
        field, sub = _optional(hints[key]), getattr(base, key, None)
        variants = _variants(field)
        if variants and sub is not None and type(sub) in variants:
            if not isinstance(value, Tagged):
                value = Tagged("!" + type(sub).__name__, value)
            field = next((v for v in variants if v.__name__ == value.tag[1:]), None)
            if field is not type(sub):
                continue  # another kind: it replaces the base's, nothing to merge into
        out[key] = tag_like(value, field, sub)
    return out


def load_typed(
    path: Path, schema, raw: dict, what: str = "scenario", moved=None, text: str | None = None, defaults=None
):
    """Check keys of ``raw`` then load ``path`` (or ``text``, named
    ``path`` in messages) as ``schema``; with ``defaults`` (an instance of
    ``schema``) the YAML is layered over it, as Drake's hardware_sim layers
    its override text (``yaml_load_typed(..., defaults=...)``: nested
    sections merge key by key, lists are replaced, a variant merges when the
    override names the same kind, untagged included (:func:`tag_like`), and
    is replaced by another kind)."""
    if defaults is not None:
        tagged = tag_like(raw, schema, defaults)
        if tagged != raw or _tags(tagged) != _tags(raw):
            raw, text = tagged, dump_yaml(tagged)
    check_keys(raw, schema, "", what, moved)
    layered = {} if defaults is None else {"defaults": defaults}
    try:
        if text is not None:
            return yaml_load_typed(schema=schema, data=text, **layered)
        return yaml_load_typed(schema=schema, filename=str(path), **layered)
    except (RuntimeError, ValueError, TypeError, AssertionError) as exc:
        raise InputError(f"{path}: {exc}") from exc


def _tags(data) -> list:
    """Every tag in ``data``, in order (two mappings equal as dicts may differ in tags)."""
    if not isinstance(data, dict):
        return []
    own = [data.tag] if isinstance(data, Tagged) else []
    return own + [t for v in data.values() for t in _tags(v)]


def include_arm(path: Path, raw: dict, what: str) -> tuple[dict, str | None]:
    """``raw`` (a scenario or scene mapping) with its ``arm_file`` read into
    ``arm`` (and the YAML text to load), or unchanged (None) without one.
    The file is looked up beside ``path``, then in the working directory;
    it holds ``arm:`` and, when ``fit_arm fit`` fitted them, ``valves:``
    (its arm_fitted.yaml). A scenario takes both (its own ``valves`` and a
    file's are refused together); a scene has no valves and takes the arm."""

    name = raw.get("arm_file")
    if not name:
        return raw, None
    if not isinstance(name, str):
        raise InputError(f"{path}: arm_file must be a file name, got {name!r}")
    if "arm" in raw:
        raise InputError(f"{path}: give arm or arm_file, not both (in a {what})")
    candidates = [path.parent / name, Path(name)]
    found = next((c for c in candidates if c.is_file()), None)
    if found is None:
        raise InputError(
            f"{path}: arm_file {name!r} not found (looked in {path.parent} and the working directory)"
        )
    included = read_yaml_mapping(found, "arm file")
    if not {"arm"} <= set(included) <= {"arm", "valves"} or not isinstance(included["arm"], dict):
        raise InputError(
            f"{found}: an arm file holds arm: (and valves: when they were fitted), "
            f"got keys {sorted(included)}"
        )
    merged = dict(raw, arm=included["arm"], arm_file=str(found))
    if "valves" in included and what == "scenario":
        if "valves" in raw:
            raise InputError(f"{path}: give valves or an arm_file with fitted valves ({found}), not both")
        merged["valves"] = included["valves"]
    return merged, dump_yaml(merged)


def override_mapping(text: str, origin: str, what: str = "scenario") -> dict | None:
    """The mapping an override text (``--scenario-text``) holds, None when
    empty; InputError for YAML that is not a mapping."""
    import yaml

    try:
        raw = load_yaml_text(text)  # tags (typed variants, e.g. !Mpc) kept
    except yaml.YAMLError as exc:
        raise InputError(f"{origin}: not valid YAML: {exc}") from exc
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise InputError(f"{origin}: must be a YAML mapping of {what} keys, got {text!r}")
    return raw
