"""Where the robot had to be stopped: edges that pass close to an earlier intervention.

An intervention says more than "this edge failed": the ground where the robot was stopped is
bad for it, whatever edge leads there next. After a put-back the robot takes a new node about a
metre back, the new node gets new edges, Trav_θ scores them from nearly the same view, and the
planner sends the robot over the same spot again: on validation site 301 one spot cost seven
interventions in ten seconds, each on a new edge. The explorer remembers where each intervention
happened (its last pose before it was stopped) and plans on no predicted edge whose segment
passes within a radius of one (:attr:`~topomap.planning.explore.ExploreConfig.incident_radius_m`).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


def edges_near(
    positions_m: FloatArray, edges: IndexArray, points_xy_m: FloatArray, radius_m: float
) -> BoolArray:
    """(E,) True for the edges whose segment passes within ``radius_m`` of any point.

    Horizontal distance: ``positions_m`` (N, 2+) node positions, ``edges`` (E, 2) node pairs,
    ``points_xy_m`` (k, 2). A k-d tree over the points finds the candidates near each edge's
    midpoint (within half the edge plus the radius) before the exact segment distance.
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    near = np.zeros(len(edges), dtype=bool)
    points = np.asarray(points_xy_m, dtype=np.float64).reshape(-1, 2)
    if len(edges) == 0 or len(points) == 0 or not radius_m > 0:
        return near
    a = np.asarray(positions_m, dtype=np.float64)[edges[:, 0], :2]
    b = np.asarray(positions_m, dtype=np.float64)[edges[:, 1], :2]
    half = 0.5 * np.hypot(*(b - a).T)
    tree = cKDTree(points)
    reach = float(half.max()) + radius_m
    candidates = tree.query_ball_point(0.5 * (a + b), r=reach)
    lengths = np.fromiter((len(c) for c in candidates), dtype=np.int64, count=len(edges))
    if lengths.sum() == 0:
        return near
    edge_of = np.repeat(np.arange(len(edges)), lengths)
    point_of = np.concatenate([np.asarray(c, dtype=np.int64) for c in candidates if c])
    ab = b[edge_of] - a[edge_of]
    ap = points[point_of] - a[edge_of]
    squared = (ab * ab).sum(axis=1)
    t = np.clip((ap * ab).sum(axis=1) / np.where(squared > 0, squared, 1.0), 0.0, 1.0)
    gap = np.hypot(*(ap - t[:, None] * ab).T)
    near[edge_of[gap <= radius_m]] = True
    return near
