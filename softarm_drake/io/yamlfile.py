"""Reading a YAML file whose top level is a mapping: scenarios, scenes,
camera files, board poses (one reader, one set of messages).

Drake's YAML schema tags variants (``rotation: !Rpy {deg: [0, 0, 30]}``);
the reader keeps such a node as a :class:`Tagged` mapping (its tag beside
its content) so that key checks can skip what Drake validates, and
:func:`dump_yaml` writes the tag back."""

from pathlib import Path

import yaml

from softarm_drake.errors import InputError


class Tagged(dict):
    """A YAML mapping, sequence or scalar with a local tag (e.g. ``!Rpy``):
    the content is in ``value`` for sequences and scalars."""

    def __init__(self, tag: str, content):
        super().__init__(content if isinstance(content, dict) else {})
        self.tag = tag
        self.value = content


class _Loader(yaml.SafeLoader):
    pass


def _tagged(loader, suffix, node):
    if isinstance(node, yaml.MappingNode):
        content = loader.construct_mapping(node, deep=True)
    elif isinstance(node, yaml.SequenceNode):
        content = loader.construct_sequence(node, deep=True)
    else:
        content = loader.construct_scalar(node)
    return Tagged("!" + suffix, content)


_Loader.add_multi_constructor("!", _tagged)


class _Dumper(yaml.SafeDumper):
    pass


def _represent_tagged(dumper, data):
    if isinstance(data.value, dict):
        return dumper.represent_mapping(data.tag, dict(data))
    if isinstance(data.value, list):
        return dumper.represent_sequence(data.tag, data.value)
    return dumper.represent_scalar(data.tag, str(data.value))


_Dumper.add_representer(Tagged, _represent_tagged)


def dump_yaml(data) -> str:
    """YAML text of ``data`` (tags of :class:`Tagged` nodes kept)."""
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False)


def load_yaml_text(text: str):
    """YAML text as data, local tags kept as :class:`Tagged` (raises yaml.YAMLError)."""
    return yaml.load(text, Loader=_Loader)  # safe: SafeLoader + tags as data


def read_yaml_mapping(path: Path, what: str) -> dict:
    """The YAML mapping in ``path`` (InputError if missing or malformed;
    ``what`` names the kind of file in the messages)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{what} file not found: {path}")
    try:
        raw = load_yaml_text(path.read_text())
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: not valid YAML: {exc}") from exc
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise InputError(f"{path}: the top level must be a mapping of {what} keys")
    return raw
