"""Obstacle scenes for planning (``docs/planning.md``): YAML files in ``planning/``.

Schema (frame A, metres; every key documented on the dataclasses)::

    start: [0.0, 0.130, 0.710]
    goal: [0.130, 0.0, 0.730]
    alert_margin: 0.030
    obstacles:
      - {name: box1, min: [0.035, 0.040, 0.650], max: [0.140, 0.140, 0.780]}

Obstacles are axis-aligned cuboids (any complex obstacle is enveloped by
cuboids [XU22 §4.3.1]); each is expanded by ``alert_margin`` in x, y and z
into its alert region. A margin not larger than half the arm's width (25 mm)
does not cover the actuators' section and draws a warning.
"""

import dataclasses as dc
import math
import warnings
from pathlib import Path

import numpy as np

from softarm_drake.arm.params import ArmParams, validate_arm_params
from softarm_drake.config.yaml_check import include_arm, load_typed
from softarm_drake.errors import InputError
from softarm_drake.io.yamlfile import read_yaml_mapping


@dc.dataclass
class Obstacle:
    """An axis-aligned cuboid obstacle."""

    name: str = "box"
    """Label (shown in Meshcat and reports)."""

    min: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Minimum corner (x, y, z), metres."""

    max: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Maximum corner (x, y, z), metres."""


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
    """The cuboids."""

    bounds_min: list[float] = dc.field(default_factory=lambda: [-0.21, -0.21, 0.45])
    """Lower corner of the planning box (grid and OMPL state space)."""

    bounds_max: list[float] = dc.field(default_factory=lambda: [0.21, 0.21, 0.99])
    """Upper corner of the planning box."""

    max_pressure_pa: float = 20e3
    """Pressure bound of the reachable workspace (the positive-pressure FEA setting)."""

    motion_resolution_m: float = 0.001
    """Motions are checked with tip steps at most this long (the tip segment
    itself exactly against the alert boxes)."""

    arm: ArmParams = dc.field(default_factory=ArmParams)
    """Arm model (kinematics, width, reachable workspace)."""

    arm_file: str = ""
    """A YAML file whose ``arm:`` section replaces ``arm`` (e.g. the fitted
    ``arm_fitted.yaml`` of ``python -m softarm_drake.calibrate fit``),
    relative to this scene file, then the working directory."""

    def expanded_boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """(mins (K, 3), maxs (K, 3)) of the alert regions."""
        if not self.obstacles:
            return np.zeros((0, 3)), np.zeros((0, 3))
        mins = np.array([o.min for o in self.obstacles], dtype=float) - self.alert_margin
        maxs = np.array([o.max for o in self.obstacles], dtype=float) + self.alert_margin
        return mins, maxs

    def real_boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """(mins (K, 3), maxs (K, 3)) of the obstacles themselves."""
        if not self.obstacles:
            return np.zeros((0, 3)), np.zeros((0, 3))
        return (
            np.array([o.min for o in self.obstacles], dtype=float),
            np.array([o.max for o in self.obstacles], dtype=float),
        )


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
        _vector3(o.min, f"obstacles[{i}].min")
        _vector3(o.max, f"obstacles[{i}].max")
        if not all(a < b for a, b in zip(o.min, o.max, strict=True)):
            raise InputError(f"obstacles[{i}] ({o.name}): min must be below max on every axis")
        if o.name in names:
            raise InputError(f"obstacles[{i}]: duplicate name {o.name!r}")
        names.add(o.name)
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
    for note in validate_scene(scene):
        warnings.warn(note, stacklevel=2)
    return scene
