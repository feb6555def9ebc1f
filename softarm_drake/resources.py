"""The built-in scenario and scene files, shipped inside the package.

The repository keeps them at the top level (``diagrams/*.yaml`` scenarios,
``planning/*.yaml`` obstacle scenes); the build maps those folders into the
package as ``softarm_drake.diagrams`` and ``softarm_drake.scenes``, so an
installed package (wheel or editable) finds them with
:mod:`importlib.resources` from any working directory.

Every command resolves a ``--scenario`` or ``--scene`` value the same way
(:func:`resolve`): an existing file first (as given, then relative to the
directories the caller names, e.g. the scenario file's own), else a built-in
name (``paper_control_test`` or ``paper_control_test.yaml``).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from softarm_drake.errors import InputError

#: kind -> the package that holds its built-in files
PACKAGES = {"scenario": "softarm_drake.diagrams", "scene": "softarm_drake.scenes"}


def _folder(kind: str) -> Path:
    folder = resources.files(PACKAGES[kind])
    path = Path(str(folder))
    if not path.is_dir():  # a zipped install: not supported (files must be readable by Drake)
        raise RuntimeError(f"built-in {kind} files are not on the file system: {folder}")
    return path


def builtin_names(kind: str) -> list[str]:
    """Names of the built-in files of ``kind`` (``scenario`` or ``scene``)."""
    return sorted(p.stem for p in _folder(kind).glob("*.yaml"))


def builtin_path(kind: str, name: str) -> Path | None:
    """The built-in file ``name`` (with or without ``.yaml``), or None."""
    stem = name[:-5] if name.endswith(".yaml") else name
    if "/" in stem or "\\" in stem or not stem:
        return None
    path = _folder(kind) / f"{stem}.yaml"
    return path if path.is_file() else None


def resolve(kind: str, value, *, relative_to=()) -> Path:
    """The file ``value`` names: a path (as given, then relative to each
    directory in ``relative_to``) or a built-in name. InputError naming the
    value and the built-in names otherwise."""
    name = Path(value)
    candidates = [name] if name.is_absolute() else [name, *(Path(d) / name for d in relative_to)]
    for path in candidates:
        if path.is_file():
            return path
    builtin = builtin_path(kind, str(value))
    if builtin is not None:
        return builtin
    raise InputError(
        f"{kind} file not found: {value} (nor a built-in {kind}; built-in: {', '.join(builtin_names(kind))})"
    )


#: the built-in camera set of ``camera: !Rendered`` (``diagrams/cameras/``)
DEFAULT_CAMERAS = "stereo_640x480"


def builtin_camera_dir(name: str = DEFAULT_CAMERAS) -> Path:
    """A built-in calibration directory (``diagrams/cameras/<name>``)."""
    return _folder("scenario") / "cameras" / name


def resolve_dir(what: str, value: str, *, relative_to=()) -> Path:
    """The directory ``value`` names: absolute as given, else relative to
    each of ``relative_to`` in turn; InputError naming it otherwise."""
    name = Path(value)
    candidates = [name] if name.is_absolute() else [Path(d) / name for d in relative_to]
    for path in candidates:
        if path.is_dir():
            return path.resolve()
    raise InputError(f"{what} not found: {value}")
