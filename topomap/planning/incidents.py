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

from dataclasses import dataclass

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
    gap = _segment_gaps(a[edge_of], b[edge_of], points[point_of])
    near[edge_of[gap <= radius_m]] = True
    return near


def _segment_gaps(a: FloatArray, b: FloatArray, points: FloatArray) -> FloatArray:
    """Distance from each point to segment a-b; (..., 2) arrays that broadcast together."""
    ab = b - a
    ap = points - a
    squared = (ab * ab).sum(axis=-1)
    t = np.clip((ap * ab).sum(axis=-1) / np.where(squared > 0, squared, 1.0), 0.0, 1.0)
    gaps: FloatArray = np.hypot(*np.moveaxis(ap - t[..., None] * ab, -1, 0))
    return gaps


@dataclass(frozen=True, slots=True, eq=False)
class NearIncidents:
    """Which of a growing map's edges pass near which of a growing list of incidents."""

    radius_m: float
    points: int
    """Incidents checked (the first ``points`` of the list)."""
    near: BoolArray
    """(E,) for the first E edges of the map: near one of those incidents."""


def update_near(
    previous: NearIncidents | None,
    positions_m: FloatArray,
    edges: IndexArray,
    points_xy_m: FloatArray,
    radius_m: float,
) -> NearIncidents:
    """:func:`edges_near` for a map and incident list that only grow, from the previous answer.

    A run's edges and incidents are append-only, so only the new edges against every incident
    and the new incidents against the old edges are checked: a replan at 10^4 nodes and
    5 x 10^4 edges costs well under a millisecond instead of a k-d tree over every edge.
    A ``previous`` for another radius, or for more edges or points than given, is ignored.
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    points = np.asarray(points_xy_m, dtype=np.float64).reshape(-1, 2)
    if (
        previous is None
        or previous.radius_m != radius_m
        or len(previous.near) > len(edges)
        or previous.points > len(points)
    ):
        return NearIncidents(
            radius_m, len(points), edges_near(positions_m, edges, points, radius_m)
        )
    old, k = len(previous.near), previous.points
    near = np.zeros(len(edges), dtype=bool)
    near[:old] = previous.near
    xy = np.asarray(positions_m, dtype=np.float64)[:, :2]
    if k < len(points) and old:
        near[:old] |= _near_any(xy[edges[:old, 0]], xy[edges[:old, 1]], points[k:], radius_m)
    if old < len(edges) and len(points):
        near[old:] |= _near_any(xy[edges[old:, 0]], xy[edges[old:, 1]], points, radius_m)
    return NearIncidents(radius_m, len(points), near)


def _near_any(a: FloatArray, b: FloatArray, points: FloatArray, radius_m: float) -> BoolArray:
    """(E,) segments a-b (E, 2) within ``radius_m`` of any of ``points`` (k, 2).

    A few points against many segments (a new incident against the map) look only at the
    segments whose first end lies within the longest segment plus the radius of the point, in
    a box; many points against a few segments (new edges against every incident) go in blocks.
    """
    near = np.zeros(len(a), dtype=bool)
    if len(a) == 0 or len(points) == 0:
        return near
    if len(points) <= _FEW_POINTS:
        reach = radius_m + float(np.sqrt(((b - a) ** 2).sum(axis=1)).max())
        for point in points:
            rows = np.flatnonzero((np.abs(a - point) <= reach).all(axis=1))
            if len(rows):
                near[rows] |= _near_block(a[rows], b[rows], point[None, :], radius_m)
        return near
    block = max(1, _BLOCK // len(a))
    for start in range(0, len(points), block):
        near |= _near_block(a, b, points[start : start + block], radius_m)
    return near


def _near_block(a: FloatArray, b: FloatArray, points: FloatArray, radius_m: float) -> BoolArray:
    """(E,) segments a-b (E, 2) within ``radius_m`` of any of ``points`` (j, 2), broadcast."""
    gaps = _segment_gaps(a[:, None, :], b[:, None, :], points[None, :, :])  # (E, j)
    out: BoolArray = np.asarray((gaps <= radius_m).any(axis=1), dtype=bool)
    return out


_FEW_POINTS = 8
"""Up to this many points, :func:`_near_any` looks at each point's box of segments."""
_BLOCK = 1 << 20
"""Segment-point pairs per block of :func:`_near_any` (about 50 MB of temporaries)."""
