"""Signed distances from tip points to a scene's obstacles and alert
regions, with Drake's point queries (``docs/planning.md``).

Used where a tip (not the arm's axes) is measured against the scene: the
tracking run's figures and the repulsion of the tracking supervisor. The
alert region's signed distance is the expanded box's for ``{min, max}``
obstacles, and the shape's distance minus ``alert_margin`` for every other
shape (its distance band), with the shape's gradient as the outward normal.
"""

import numpy as np
from pydrake.geometry import GeometryInstance, ProximityProperties, SceneGraph


class ObstacleDistance:
    """Point queries against every part of a scene (one anchored SceneGraph)."""

    def __init__(self, scene):
        self.parts = scene.parts()
        sg = SceneGraph()
        source = sg.RegisterSource("obstacle_distance")
        self._real, self._alert = {}, {}
        for k, part in enumerate(self.parts):
            gid = sg.RegisterAnchoredGeometry(source, GeometryInstance(part.X_AG, part.shape, f"real_{k}"))
            sg.AssignRole(source, gid, ProximityProperties())
            self._real[gid] = k
            if part.alert_shape is not None:
                aid = sg.RegisterAnchoredGeometry(
                    source, GeometryInstance(part.X_AG, part.alert_shape, f"alert_{k}")
                )
                sg.AssignRole(source, aid, ProximityProperties())
                self._alert[aid] = k
        self._sg = sg
        self._context = sg.CreateDefaultContext()
        self._margin = np.array([0.0 if p.alert_shape is not None else p.margin for p in self.parts])

    def __len__(self) -> int:
        return len(self.parts)

    def distances(self, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(real (N, K), alert (N, K), alert normals (N, K, 3)): signed
        distances (negative inside) of points (N, 3) to each part and to its
        alert region, and the unit direction that increases the latter."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        n, k = len(pts), len(self.parts)
        real = np.full((n, k), np.inf)
        alert = np.full((n, k), np.inf)
        normal = np.zeros((n, k, 3))
        if k == 0:
            return real, alert, normal
        query = self._sg.get_query_output_port().Eval(self._context)
        banded = self._margin > 0
        for i, p in enumerate(pts):
            for r in query.ComputeSignedDistanceToPoint(p, np.inf):
                g = r.id_G
                if g in self._real:
                    j = self._real[g]
                    real[i, j] = r.distance
                    if banded[j]:
                        alert[i, j] = r.distance - self._margin[j]
                        normal[i, j] = r.grad_W
                else:
                    j = self._alert[g]
                    alert[i, j] = r.distance
                    normal[i, j] = r.grad_W
        return real, alert, normal

    def nearest(self, points) -> np.ndarray:
        """Distance (N,) of each point to the nearest obstacle surface (inf without obstacles)."""
        real, _, _ = self.distances(points)
        return real.min(axis=1) if len(self.parts) else np.full(len(real), np.inf)
