"""Obstacles in a station's SceneGraph and the arm body's clearance from
them (``docs/tracking.md``): the real arm body against the real, unexpanded
obstacles, with Drake geometry queries. The simulated station of a tracking
run and the rig emulator holding a scene both build them here."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    CollisionFilterDeclaration,
    GeometryInstance,
    GeometrySet,
    IllustrationProperties,
    MakePhongIllustrationProperties,
    PerceptionProperties,
    ProximityProperties,
    QueryObject,
    RenderLabel,
    Rgba,
)
from pydrake.systems.framework import LeafSystem

OBSTACLE_RGBA = [0.63, 0.32, 0.18, 1.0]
ALERT_RGBA = [1.0, 0.65, 0.0, 0.18]


class BodyClearanceMonitor(LeafSystem):
    """Least signed distance between any part of the arm's body (PEA1 and PEA2
    cylinders of the arm's width, the PBA, the tip ball) and the obstacles.

    .. pydrake_system::

        name: BodyClearanceMonitor
        input_ports:
        - query
        output_ports:
        - body_clearance
        - contact

    - ``query``: SceneGraph's QueryObject.
    - ``body_clearance`` (1, m): least distance (negative = penetration).
    - ``contact`` (1): 1 if the body touches or penetrates an obstacle.
    """

    def __init__(self, *, arm_ids, obstacle_ids):
        super().__init__()
        self._arm = set(arm_ids)
        self._obstacles = set(obstacle_ids)
        self._query = self.DeclareAbstractInputPort("query", AbstractValue.Make(QueryObject()))
        self.DeclareVectorOutputPort("body_clearance", 1, lambda c, o: o.SetAtIndex(0, self.clearance(c)))
        self.DeclareVectorOutputPort(
            "contact", 1, lambda c, o: o.SetAtIndex(0, float(self.clearance(c) <= 0))
        )

    def clearance(self, context) -> float:
        if not self._obstacles:
            return float("inf")
        query = self._query.Eval(context)
        best = np.inf
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(max_distance=2.0):
            a, b = pair.id_A, pair.id_B
            if (a in self._arm and b in self._obstacles) or (b in self._arm and a in self._obstacles):
                best = min(best, pair.distance)
        return float(best)


def add_obstacles(builder, scene_graph, geometry, scene):
    """Register the scene's obstacles, every part of every shape
    (proximity, illustration and perception: rendered cameras see them) and
    alert regions (illustration only, transparent; rounded bands for shapes)
    in ``scene_graph``, and add a :class:`BodyClearanceMonitor` named
    ``body_monitor``, which is returned (the station logs its clearance as
    ground truth)."""
    from softarm_drake.planning.obstacles import alert_display_shape

    source = scene_graph.RegisterSource("obstacles")
    obstacle_ids = []
    for k, part in enumerate(scene.parts()):
        gid = scene_graph.RegisterAnchoredGeometry(
            source, GeometryInstance(part.X_AG, part.shape, f"obstacle_{part.obstacle}_{k}")
        )
        scene_graph.AssignRole(source, gid, ProximityProperties())
        scene_graph.AssignRole(source, gid, MakePhongIllustrationProperties(OBSTACLE_RGBA))
        seen = PerceptionProperties()  # a rendered camera sees it (and it may hide the ball)
        seen.AddProperty("phong", "diffuse", Rgba(*OBSTACLE_RGBA))
        seen.AddProperty("label", "id", RenderLabel(100 + k))
        scene_graph.AssignRole(source, gid, seen)
        obstacle_ids.append(gid)
        shape, X_AG = alert_display_shape(part)
        aid = scene_graph.RegisterAnchoredGeometry(
            source, GeometryInstance(X_AG, shape, f"alert_{part.obstacle}_{k}")
        )
        props: IllustrationProperties = MakePhongIllustrationProperties(ALERT_RGBA)
        scene_graph.AssignRole(source, aid, props)
    arm_ids = list(geometry.geometry_ids.values())
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(GeometrySet(arm_ids))
    )
    monitor = builder.AddNamedSystem(
        "body_monitor", BodyClearanceMonitor(arm_ids=arm_ids, obstacle_ids=obstacle_ids)
    )
    builder.Connect(scene_graph.get_query_output_port(), monitor.GetInputPort("query"))
    return monitor


def scene_setup_for(scene):
    """The ``scene_setup`` of :func:`~softarm_drake.stations.sim.MakeSimStation`
    that puts ``scene``'s obstacles and the body monitor into the station."""

    def setup(builder, scene_graph, geometry):
        return add_obstacles(builder, scene_graph, geometry, scene)

    return setup
