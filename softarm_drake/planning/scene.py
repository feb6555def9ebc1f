"""Obstacle scenes for planning (``docs/planning.md``): YAML files in ``planning/``.

Schema (frame A, metres; every key documented on the dataclasses)::

    start: [0.0, 0.130, 0.710]
    goal: [0.130, 0.0, 0.730]
    alert_margin: 0.030
    obstacles:
      - {name: box1, min: [0.035, 0.040, 0.650], max: [0.140, 0.140, 0.780]}

      - {name: ball, sphere: {radius: 0.04}, X_AO: {translation: [0.10, -0.10, 0.72]}}
      - {name: post, cylinder: {radius: 0.02, length: 0.40},
         X_AO: {translation: [-0.08, 0.05, 0.80], rotation: !Rpy {deg: [0, 0, 0]}}}
      - {name: part, mesh: {file: part.obj, scale: 1.0}, X_AO: {...}}     # convex hull
      - {name: fixture, model: {file: fixture.sdf}}                       # Drake's Parser

A ``{min, max}`` obstacle is the paper's axis-aligned cuboid, expanded by
``alert_margin`` in x, y and z into its alert region [XU22 §4.3.1]. Every
other shape is posed in A by ``X_AO`` (Drake's transform schema) and its
alert region is the distance band: signed distance below ``alert_margin``
(:mod:`softarm_drake.planning.obstacles`). Mesh and model files are relative
to the scene file. A margin not larger than half the arm's width (25 mm)
does not cover the actuators' section and draws a warning.
"""

import dataclasses as dc
import math
import warnings
from pathlib import Path

from pydrake.common.schema import Transform

from softarm_drake.arm.params import ArmParams, validate_arm_params
from softarm_drake.config.yaml_check import include_arm, load_typed
from softarm_drake.errors import InputError
from softarm_drake.io.yamlfile import read_yaml_mapping
from softarm_drake.planning.obstacles import Part, obstacle_parts


@dc.dataclass
class SphereSpec:
    radius: float = 0.0
    """Radius, metres (centre at O)."""


@dc.dataclass
class CylinderSpec:
    radius: float = 0.0
    """Radius, metres."""
    length: float = 0.0
    """Length along O's z axis, centred on O, metres."""


@dc.dataclass
class BoxSpec:
    size: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Edge lengths along O's x, y, z, centred on O, metres."""


@dc.dataclass
class EllipsoidSpec:
    radii: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Semi-axes along O's x, y, z, metres."""


@dc.dataclass
class MeshSpec:
    file: str = ""
    """A mesh file (.obj, .vtk, .gltf), relative to the scene file; its convex hull is the obstacle."""
    scale: float = 1.0
    """Uniform scale of the file's coordinates to metres."""


@dc.dataclass
class ModelSpec:
    file: str = ""
    """An SDFormat, URDF or MJCF file, relative to the scene file; its collision geometry is the obstacle."""


@dc.dataclass
class Obstacle:
    """One obstacle: ``min``/``max`` (the paper's axis-aligned cuboid) or
    exactly one shape posed by ``X_AO`` (module docstring)."""

    name: str = "box"
    """Label (shown in Meshcat and reports)."""

    min: list[float] | None = None
    """Axis-aligned cuboid: minimum corner (x, y, z), metres."""

    max: list[float] | None = None
    """Axis-aligned cuboid: maximum corner (x, y, z), metres."""

    sphere: SphereSpec | None = None
    cylinder: CylinderSpec | None = None
    capsule: CylinderSpec | None = None
    box: BoxSpec | None = None
    ellipsoid: EllipsoidSpec | None = None
    mesh: MeshSpec | None = None
    model: ModelSpec | None = None

    X_AO: Transform = dc.field(default_factory=Transform)
    """Pose of the shape's frame O in A (Drake's transform schema: translation,
    rotation ``!Rpy {deg: [...]}`` or ``!AngleAxis``); a model's world frame."""


@dc.dataclass
class Scene:
    """A planning problem: start, goal, obstacles, alert margin."""

    name: str = ""
    """Short name (defaults to the file stem)."""

    description: str = ""
    """Free text."""

    start: list[float] = dc.field(default_factory=lambda: [0.0, 0.130, 0.710])
    """Start tip position."""

    goal: list[float] = dc.field(default_factory=lambda: [0.130, 0.0, 0.730])
    """Goal tip position."""

    alert_margin: float = 0.030
    """Expansion of every obstacle in x, y and z (the alert region)."""

    obstacles: list[Obstacle] = dc.field(default_factory=list)
    """The obstacles."""

    bounds_min: list[float] = dc.field(default_factory=lambda: [-0.21, -0.21, 0.45])
    """Lower corner of the planning box (grid and OMPL state space)."""

    bounds_max: list[float] = dc.field(default_factory=lambda: [0.21, 0.21, 0.99])
    """Upper corner of the planning box."""

    max_pressure_pa: float = 20e3
    """Pressure bound of the reachable workspace (the positive-pressure FEA setting)."""

    motion_resolution_m: float = 0.001
    """Motions are checked with tip steps at most this long (the analytic
    checker also tests the tip segment itself exactly)."""

    arm: ArmParams = dc.field(default_factory=ArmParams)
    """Arm model (kinematics, width, reachable workspace)."""

    arm_file: str = ""
    """A YAML file whose ``arm:`` section replaces ``arm`` (e.g. the fitted
    ``arm_fitted.yaml`` of ``python -m softarm_drake.fit_arm fit``),
    relative to this scene file, then the working directory."""

    def parts(self) -> list[Part]:
        """Every obstacle as convex parts posed in A (InputError naming a bad one)."""
        return obstacle_parts(self)

    def has_only_boxes(self) -> bool:
        """Are all obstacles ``{min, max}`` cuboids?"""
        return all(o.min is not None for o in self.obstacles)


def _vector3(v, name: str) -> None:
    if len(v) != 3 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v):
        raise InputError(f"{name} must be 3 finite numbers (metres), got {v!r}")


def validate_scene(scene: Scene) -> list[str]:
    """Raise InputError naming a bad field; returns warnings."""
    _vector3(scene.start, "start")
    _vector3(scene.goal, "goal")
    _vector3(scene.bounds_min, "bounds_min")
    _vector3(scene.bounds_max, "bounds_max")
    if not all(a < b for a, b in zip(scene.bounds_min, scene.bounds_max, strict=True)):
        raise InputError("bounds_min must be below bounds_max on every axis")
    for name in ("alert_margin", "max_pressure_pa", "motion_resolution_m"):
        v = getattr(scene, name)
        if not (math.isfinite(v) and v >= 0):
            raise InputError(f"{name} must be a finite number >= 0, got {v!r}")
    if scene.motion_resolution_m <= 0:
        raise InputError("motion_resolution_m must be > 0")
    names = set()
    for i, o in enumerate(scene.obstacles):
        if not o.name or o.name in names:
            raise InputError(f"obstacles[{i}]: {'duplicate' if o.name else 'empty'} name {o.name!r}")
        names.add(o.name)
    obstacle_parts(scene)  # every shape, pose and file
    try:
        validate_arm_params(scene.arm)
    except ValueError as exc:
        raise InputError(str(exc)) from exc
    notes = []
    half_width = scene.arm.outer_width_m / 2
    if scene.obstacles and scene.alert_margin <= half_width:
        notes.append(
            f"alert_margin {scene.alert_margin} m is not larger than half the arm's width "
            f"({half_width} m): the arm's body may touch obstacles its axes clear"
        )
    return notes


def load_scene(path: str | Path) -> Scene:
    """Load and validate a scene file (InputError on bad input; warns on a thin margin)."""
    path = Path(path)
    raw = read_yaml_mapping(path, "scene")
    raw, text = include_arm(path, raw, "scene")
    scene = load_typed(path, Scene, raw, what="scene", text=text)
    if not scene.name:
        scene = dc.replace(scene, name=path.stem)
    for o in scene.obstacles:  # files are relative to the scene file
        for spec in (o.mesh, o.model):
            if spec is not None and spec.file and not Path(spec.file).is_absolute():
                spec.file = str((path.parent / spec.file).resolve())
    for note in validate_scene(scene):
        warnings.warn(note, stacklevel=2)
    return scene


def scene_yaml(scene: Scene) -> str:
    """The whole scene as YAML (mesh and model files as absolute paths):
    what a run log keeps and a rig declares, loadable by :func:`scene_from_yaml`."""
    from pydrake.common.yaml import yaml_dump_typed

    return yaml_dump_typed(scene)


def scene_from_yaml(text: str, what: str = "scene") -> Scene:
    """A scene from :func:`scene_yaml`'s text, validated (InputError naming ``what``)."""
    from pydrake.common.yaml import yaml_load_typed

    try:
        scene = yaml_load_typed(schema=Scene, data=text)
    except (RuntimeError, ValueError, TypeError, AssertionError) as exc:
        raise InputError(f"{what}: {exc}") from exc
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a thin margin was warned about where the scene was loaded
        validate_scene(scene)
    return scene


def obstacles_digest(scene: Scene) -> str:
    """sha256 of the obstacles' canonical YAML (their names, shapes and
    poses in frame A, nothing else): two scenes with this digest put the
    same obstacles in the same places, whatever else differs (start, goal,
    margins, the file's formatting)."""
    import hashlib

    from pydrake.common.yaml import yaml_dump_typed

    text = yaml_dump_typed(Scene(obstacles=list(scene.obstacles)))  # every other field at its default
    return hashlib.sha256(text.encode()).hexdigest()


def compare_scenes(planned: Scene, bench: Scene) -> dict:
    """How the obstacles a bench declares relate to the planned ones:
    ``match`` (the same digest), ``displaced`` (the same obstacle names,
    some in other places or of other sizes: which ones in ``moved``) or
    ``different`` (other obstacles: ``missing`` and ``extra`` name them)."""
    a = {o.name: o for o in planned.obstacles}
    b = {o.name: o for o in bench.obstacles}
    if obstacles_digest(planned) == obstacles_digest(bench):
        status, moved = "match", []
    elif set(a) == set(b):
        moved = sorted(
            n
            for n in a
            if obstacles_digest(dc.replace(planned, obstacles=[a[n]]))
            != obstacles_digest(dc.replace(bench, obstacles=[b[n]]))
        )
        status = "displaced"
    else:
        status, moved = "different", []
    return {
        "status": status,
        "planned": {"name": planned.name, "digest": obstacles_digest(planned)},
        "bench": {"name": bench.name, "digest": obstacles_digest(bench)},
        "moved": moved,
        "missing": sorted(set(a) - set(b)),
        "extra": sorted(set(b) - set(a)),
    }
