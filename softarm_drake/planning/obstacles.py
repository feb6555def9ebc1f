"""A scene's obstacles as Drake shapes posed in frame A (``docs/planning.md``).

Every obstacle becomes one or more convex :class:`Part` s:

* ``aabb``: a ``{min, max}`` obstacle, the paper's axis-aligned cuboid. Its
  alert region is the cuboid expanded by ``alert_margin`` on every side
  [XU22 §4.3.1] (``alert_shape``, ``margin`` 0);
* ``sphere``, ``capsule``, ``cylinder``, ``box``, ``ellipsoid``: Drake's
  shapes of those names, posed by the obstacle's ``X_AO``;
* ``convex``: a mesh file, taken as its convex hull (as Drake's proximity
  queries take it);
* a ``model`` file (SDFormat, URDF, MJCF) is loaded with Drake's ``Parser``;
  each collision geometry is a part (meshes as their convex hulls), posed where
  the model's default configuration puts it, then by ``X_AO``.

For every kind but ``aabb`` the alert region is the *distance band*: the
points whose signed distance to the part is below ``alert_margin``
(Drake's signed distance; the band of a box is a rounded box).

The analytic kernel covers ``aabb``, ``sphere``, ``capsule``, ``box`` and
``cylinder`` parts (:func:`analytic_arrays`); the Drake checker covers every
kind (ellipsoids and convex meshes only there).
"""

from __future__ import annotations

import dataclasses as dc
import math
from pathlib import Path

import numpy as np
from pydrake.geometry import Box, Capsule, Convex, Cylinder, Ellipsoid, Mesh, Sphere
from pydrake.math import RigidTransform

from softarm_drake.errors import InputError

#: shape keys of a scene obstacle (besides ``min``/``max``)
SHAPE_KEYS = ("sphere", "cylinder", "capsule", "box", "ellipsoid", "mesh", "model")
#: part kinds the compiled analytic kernel handles
ANALYTIC_KINDS = frozenset({"aabb", "sphere", "capsule", "box", "cylinder"})
#: model file types Drake's Parser reads
MODEL_SUFFIXES = (".sdf", ".urdf", ".xml")


@dc.dataclass(frozen=True)
class Part:
    """One convex piece of an obstacle, posed in frame A."""

    obstacle: str
    """Name of the scene obstacle it belongs to."""
    kind: str
    """aabb | sphere | capsule | cylinder | box | ellipsoid | convex."""
    shape: object
    """The real obstacle (a ``pydrake.geometry`` shape in frame G)."""
    X_AG: RigidTransform
    """Pose of the shape's frame G in A."""
    margin: float
    """Distance band of the alert region (0 for ``aabb``: ``alert_shape`` is the region)."""
    alert_shape: object | None = None
    """``aabb`` only: the expanded box (centred on G)."""

    @property
    def centre(self) -> np.ndarray:
        return self.X_AG.translation()

    @property
    def radius(self) -> float:
        """Radius about :attr:`centre` of a sphere holding the real shape."""
        return bounding_radius(self.shape)

    @property
    def alert_radius(self) -> float:
        """Radius about :attr:`centre` of a sphere holding the alert region."""
        if self.alert_shape is not None:
            return bounding_radius(self.alert_shape)
        return self.radius + self.margin

    @property
    def label(self) -> str:
        return self.obstacle


def bounding_radius(shape) -> float:
    """Radius of a sphere about the shape's frame origin that holds it."""
    if isinstance(shape, Sphere):
        return shape.radius()
    if isinstance(shape, Box):
        return 0.5 * math.sqrt(shape.width() ** 2 + shape.depth() ** 2 + shape.height() ** 2)
    if isinstance(shape, Cylinder):
        return math.hypot(shape.radius(), shape.length() / 2)
    if isinstance(shape, Capsule):
        return shape.radius() + shape.length() / 2
    if isinstance(shape, Ellipsoid):
        return max(shape.a(), shape.b(), shape.c())
    if isinstance(shape, Convex | Mesh):
        hull = shape.GetConvexHull()
        return max(float(np.linalg.norm(hull.vertex(i))) for i in range(hull.num_vertices()))
    raise TypeError(f"unsupported shape {type(shape).__name__}")


def _fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = math.pi * (1 + 5**0.5) * i
    return np.column_stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)])


def shape_points(shape, n: int = 48) -> np.ndarray:
    """Points (M, 3) in the shape's frame whose convex hull is the shape
    (exactly for boxes and convex meshes, to ``n`` facets for round shapes)."""
    ring = np.linspace(0, 2 * math.pi, n, endpoint=False)
    circle = np.column_stack([np.cos(ring), np.sin(ring), np.zeros(n)])
    if isinstance(shape, Sphere):
        return shape.radius() * _fibonacci_sphere(4 * n)
    if isinstance(shape, Ellipsoid):
        return _fibonacci_sphere(4 * n) * [shape.a(), shape.b(), shape.c()]
    if isinstance(shape, Box):
        h = np.array([shape.width(), shape.depth(), shape.height()]) / 2
        return np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    if isinstance(shape, Cylinder):
        r, half = shape.radius(), shape.length() / 2
        return np.vstack([r * circle + [0, 0, -half], r * circle + [0, 0, half]])
    if isinstance(shape, Capsule):
        r, half = shape.radius(), shape.length() / 2
        s = r * _fibonacci_sphere(4 * n)
        return np.vstack([s + [0, 0, -half], s + [0, 0, half]])
    if isinstance(shape, Convex | Mesh):
        hull = shape.GetConvexHull()
        return np.array([hull.vertex(i) for i in range(hull.num_vertices())])
    raise TypeError(f"unsupported shape {type(shape).__name__}")


def hull_mesh(points_A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3), triangles (T, 3), outward-wound) of the convex hull."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(points_A)
    tris = hull.simplices.copy()
    centre = points_A[hull.vertices].mean(axis=0)
    for t in tris:  # wind every facet outwards
        a, b, c = points_A[t]
        if np.dot(np.cross(b - a, c - a), a - centre) < 0:
            t[1], t[2] = t[2], t[1]
    return points_A, tris


def part_surface(part: Part, *, alert: bool, n: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """Triangle mesh (vertices in A, triangles) of the part or of its alert
    region: the band is the hull of the shape's points swept by a sphere of
    radius ``margin`` (the Minkowski sum: rounded edges and corners)."""
    if alert and part.alert_shape is not None:
        local = shape_points(part.alert_shape, n)
    else:
        local = shape_points(part.shape, n)
        if alert and part.margin > 0:
            local = (local[:, None, :] + part.margin * _fibonacci_sphere(3 * n)[None]).reshape(-1, 3)
    X = part.X_AG
    pts = local @ X.rotation().matrix().T + X.translation()
    return hull_mesh(pts)


# --- building parts from a scene ---------------------------------------------------------


def _positive(values, what: str) -> None:
    if not all(isinstance(v, int | float) and math.isfinite(v) and v > 0 for v in values):
        raise InputError(f"{what} must be finite numbers > 0 (metres), got {list(values)!r}")


def _pose(o, where: str) -> RigidTransform:
    t = o.X_AO
    if t.base_frame not in (None, "", "A"):
        raise InputError(f"{where}.X_AO: base_frame must be A (or left out), got {t.base_frame!r}")
    try:
        return t.GetDeterministicValue()
    except Exception as exc:  # a random Rotation/translation has no fixed value
        raise InputError(f"{where}.X_AO must be a fixed pose: {exc}") from exc


def _given(o) -> list[str]:
    keys = [k for k in SHAPE_KEYS if getattr(o, k) is not None]
    if o.min is not None or o.max is not None:
        keys.insert(0, "min/max")
    return keys


def _model_parts(path: Path, X_AO: RigidTransform, where: str) -> list[tuple[object, RigidTransform]]:
    """(shape, X_AG) of every collision geometry of a model file."""
    from pydrake.geometry import GeometrySet, Role
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    try:
        Parser(plant).AddModels(str(path))
        plant.Finalize()
    except Exception as exc:  # Parser reports malformed files with RuntimeError
        raise InputError(f"{where}: cannot load model {path}: {exc}") from exc
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    inspector = query.inspector()
    ids = inspector.GetGeometryIds(GeometrySet(inspector.GetAllFrameIds()), Role.kProximity)
    if not ids:
        raise InputError(f"{where}: model {path} has no collision geometry")
    return [
        (inspector.GetShape(g), X_AO @ query.GetPoseInWorld(g))
        for g in sorted(ids, key=lambda g: g.get_value())
    ]


def _convex(shape, where: str):
    """A model's or a scene's mesh as Drake's Convex (its hull)."""
    if isinstance(shape, Mesh):
        shape = Convex(shape.source(), shape.scale3())
    try:
        vertices = shape.GetConvexHull().num_vertices()
    except Exception as exc:  # unreadable or degenerate mesh
        raise InputError(f"{where}: cannot take the convex hull of the mesh: {exc}") from exc
    if vertices < 4:
        raise InputError(f"{where}: the mesh's convex hull is flat (fewer than 4 vertices)")
    return shape


_KIND_OF = {Sphere: "sphere", Capsule: "capsule", Cylinder: "cylinder", Box: "box", Ellipsoid: "ellipsoid"}


def _part_from_shape(name, shape, X_AG, margin, where) -> Part:
    if isinstance(shape, Mesh | Convex):
        return Part(name, "convex", _convex(shape, where), X_AG, margin)
    kind = _KIND_OF.get(type(shape))
    if kind is None:
        raise InputError(f"{where}: shape {type(shape).__name__} cannot be an obstacle (not bounded)")
    return Part(name, kind, shape, X_AG, margin)


def obstacle_parts(scene) -> list[Part]:
    """Every obstacle of ``scene`` as parts (InputError naming a bad obstacle)."""
    parts = []
    m = float(scene.alert_margin)
    for i, o in enumerate(scene.obstacles):
        where = f"obstacles[{i}] ({o.name})"
        given = _given(o)
        if len(given) != 1:
            raise InputError(
                f"{where} needs exactly one of min/max, {', '.join(SHAPE_KEYS)}; got "
                f"{', '.join(given) if given else 'none'}"
            )
        X = _pose(o, where)
        kind = given[0]
        if kind == "min/max":
            if o.min is None or o.max is None:
                raise InputError(f"{where}: give both min and max")
            for key in ("min", "max"):
                v = getattr(o, key)
                if len(v) != 3 or not all(math.isfinite(x) for x in v):
                    raise InputError(f"{where}.{key} must be 3 finite numbers (metres), got {v!r}")
            mn, mx = np.asarray(o.min, float), np.asarray(o.max, float)
            if not np.all(mn < mx):
                raise InputError(f"{where}: min must be below max on every axis")
            if not X.IsExactlyIdentity():
                raise InputError(
                    f"{where}: a min/max box is axis-aligned in A; for a posed box write "
                    "box: {size: [...]} with X_AO"
                )
            size = mx - mn
            parts.append(
                Part(o.name, "aabb", Box(*size), RigidTransform((mn + mx) / 2), 0.0, Box(*(size + 2 * m)))
            )
        elif kind == "sphere":
            _positive([o.sphere.radius], f"{where}.sphere.radius")
            parts.append(Part(o.name, "sphere", Sphere(o.sphere.radius), X, m))
        elif kind in ("cylinder", "capsule"):
            spec = getattr(o, kind)
            _positive([spec.radius, spec.length], f"{where}.{kind} radius and length")
            shape = (Cylinder if kind == "cylinder" else Capsule)(spec.radius, spec.length)
            parts.append(Part(o.name, kind, shape, X, m))
        elif kind == "box":
            if len(o.box.size) != 3:
                raise InputError(f"{where}.box.size must be 3 numbers (metres), got {o.box.size!r}")
            _positive(o.box.size, f"{where}.box.size")
            parts.append(Part(o.name, "box", Box(*o.box.size), X, m))
        elif kind == "ellipsoid":
            if len(o.ellipsoid.radii) != 3:
                raise InputError(f"{where}.ellipsoid.radii must be 3 numbers, got {o.ellipsoid.radii!r}")
            _positive(o.ellipsoid.radii, f"{where}.ellipsoid.radii")
            parts.append(Part(o.name, "ellipsoid", Ellipsoid(*o.ellipsoid.radii), X, m))
        elif kind == "mesh":
            path = Path(o.mesh.file)
            _positive([o.mesh.scale], f"{where}.mesh.scale")
            if not path.is_file():
                raise InputError(f"{where}: mesh file {o.mesh.file} not found")
            if path.suffix.lower() not in (".obj", ".vtk", ".gltf"):
                raise InputError(f"{where}: mesh file {path.name} must be .obj, .vtk or .gltf")
            parts.append(Part(o.name, "convex", _convex(Convex(str(path), o.mesh.scale), where), X, m))
        else:  # model
            path = Path(o.model.file)
            if not path.is_file():
                raise InputError(f"{where}: model file {o.model.file} not found")
            if path.suffix.lower() not in MODEL_SUFFIXES:
                raise InputError(
                    f"{where}: model file {path.name} must be one of {', '.join(MODEL_SUFFIXES)}"
                )
            for shape, X_AG in _model_parts(path, X, where):
                parts.append(_part_from_shape(o.name, shape, X_AG, m, where))
    return parts


def analytic_uncovered(parts) -> list[str]:
    """``"name (kind)"`` of every part the analytic kernel does not cover
    (sorted, each once; empty when it covers them all)."""
    return sorted({f"{p.obstacle} ({p.kind})" for p in parts if p.kind not in ANALYTIC_KINDS})


def analytic_arrays(parts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(bmin (K, 3), bmax (K, 3), shapes (S, 17)) of the alert regions for
    the compiled kernel: expanded boxes of ``aabb`` parts, and one row per
    sphere, capsule, box or cylinder (:data:`kernel.SHAPE_COLUMNS`).
    ValueError on other kinds."""
    from softarm_drake.planning import kernel

    bmin, bmax, rows = [], [], []
    for p in parts:
        c = p.X_AG.translation()
        R = p.X_AG.rotation().matrix()
        row = np.zeros(kernel.SHAPE_COLUMNS)
        if p.kind == "aabb":
            s = p.alert_shape
            h = np.array([s.width(), s.depth(), s.height()]) / 2
            bmin.append(c - h)
            bmax.append(c + h)
            continue
        if p.kind in ("sphere", "capsule"):
            half = 0.0 if p.kind == "sphere" else p.shape.length() / 2
            row[0:3], row[3:6] = c - R[:, 2] * half, c + R[:, 2] * half
            row[15], row[16] = kernel.SHAPE_CAPSULE, p.shape.radius() + p.margin
        elif p.kind == "box":
            row[0:9], row[9:12] = R.ravel(), c
            row[12:15] = np.array([p.shape.width(), p.shape.depth(), p.shape.height()]) / 2
            row[15], row[16] = kernel.SHAPE_BOX, p.margin
        elif p.kind == "cylinder":
            row[0:9], row[9:12] = R.ravel(), c
            row[12:15] = [p.shape.radius(), p.shape.radius(), p.shape.length() / 2]
            row[15], row[16] = kernel.SHAPE_CYLINDER, p.margin
        else:
            raise ValueError(f"obstacle {p.obstacle!r} ({p.kind}) is not covered by the analytic kernel")
        rows.append(row)
    return (
        np.ascontiguousarray(np.reshape(bmin, (-1, 3)), dtype=float),
        np.ascontiguousarray(np.reshape(bmax, (-1, 3)), dtype=float),
        np.ascontiguousarray(np.reshape(rows, (-1, kernel.SHAPE_COLUMNS)), dtype=float),
    )


def _obj_text(vertices, triangles) -> str:
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in triangles]
    return "\n".join(lines) + "\n"


def alert_display_shape(part: Part) -> tuple[object, RigidTransform]:
    """(shape, X_AG) that shows the part's alert region: the expanded box,
    the grown sphere or capsule (exact), or else the rounded band as an
    in-memory mesh in A (:func:`part_surface`)."""
    from pydrake.common import MemoryFile
    from pydrake.geometry import InMemoryMesh

    if part.alert_shape is not None:
        return part.alert_shape, part.X_AG
    m = part.margin
    if part.kind == "sphere":
        return Sphere(part.shape.radius() + m), part.X_AG
    if part.kind == "capsule":
        return Capsule(part.shape.radius() + m, part.shape.length()), part.X_AG
    vertices, triangles = part_surface(part, alert=True)
    used = np.unique(triangles)
    remap = np.full(len(vertices), -1)
    remap[used] = np.arange(len(used))
    text = _obj_text(vertices[used], remap[triangles])
    mesh = Mesh(InMemoryMesh(mesh_file=MemoryFile(text, ".obj", f"alert_{part.obstacle}.obj")), 1.0)
    return mesh, RigidTransform()


def hull_triangles(part: Part) -> tuple[np.ndarray, np.ndarray]:
    """A convex part's hull as a triangle mesh in frame A: vertices (n, 3)
    and triangles (m, 3) of vertex indices (each face fanned from its first
    vertex), for viewers that draw meshes (the MCAP markers, Rerun)."""
    hull = part.shape.GetConvexHull()
    X = part.X_AG
    v = np.array([X.multiply(hull.vertex(i)) for i in range(hull.num_vertices())])
    tris = []
    for f in range(hull.num_elements()):
        face = hull.element(f)
        idx = [face.vertex(j) for j in range(face.num_vertices())]
        tris += [[idx[0], idx[j], idx[j + 1]] for j in range(1, len(idx) - 1)]
    return v, np.asarray(tris, dtype=int).reshape(-1, 3)
