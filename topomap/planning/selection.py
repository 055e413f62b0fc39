"""Frontier selection on the planning graph: path time, and an open tour over frontier clusters.

:class:`~topomap.planning.heuristic.Selection` ``KINEMATIC`` and ``EUCLIDEAN`` rank a frontier by
the straight line to it; at 1 ha obstacles make that lie, and greedy nearest-first leaves pockets
behind that cost a long trip back later. The two rankings here use the planning graph
:func:`topomap.planning.explore.plan_next` already builds:

- ``PATH_TIME`` (:func:`path_times_s`): one Dijkstra from the start node gives the candidates'
  shortest-path lengths; the cost is the turn toward the path's first hop at the top turn rate
  plus that length at the top speed. The search stops once no open candidate can beat the best.
- ``TOUR`` (:func:`tour_choice`): the candidates are grouped into clusters (8-connected frontier
  cells within one tile of :data:`CLUSTER_TILE_CELLS` x :data:`CLUSTER_TILE_CELLS` cells, so that
  one long frontier strip becomes several stops); an open tour from the robot through the
  clusters (greedy, then 2-opt) costs the robot's leg by path time and the legs between
  clusters by straight-line time between their centroids. The robot
  heads for the first cluster of the tour, to its candidate of least path time. A pocket beside
  the robot comes first when leaving it for later would cost the way back.

Everything is pure: arrays in, indices out. The loops are compiled
(:mod:`topomap.planning.selection_kernel`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from topomap.config import FrontierConfig
from topomap.frontiers import GridExtent, map_grid
from topomap.model import TopoMap
from topomap.planning.astar import Adjacency
from topomap.planning.selection_kernel import open_tour_kernel, path_times_kernel

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]

CLUSTER_TILE_CELLS = 4
"""Side of the square tiles (in λ cells: 8 m at λ = 2 m) that bound one frontier cluster."""


@dataclass(frozen=True, slots=True)
class SelectionGraph:
    """What the graph-based rankings need beside the candidates: the planning graph and start."""

    adjacency: Adjacency
    """The zone-clipped traversable graph :func:`~topomap.planning.explore.plan_next` plans on."""
    start: int
    """The node paths start from."""
    frontiers: FrontierConfig
    """λ and R: the cells the tour clusters."""


def path_times_s(
    graph: SelectionGraph,
    xy_m: FloatArray,
    yaw_rad: float,
    targets: IndexArray,
    max_speed_mps: float,
    max_turn_radps: float,
    *,
    is_least_only: bool = False,
) -> FloatArray:
    """Turn-then-drive times (t,) along the planning graph to the nodes ``targets`` (t,).

    ``t = |wrap(bearing to the first hop - yaw)| / max_turn_radps + path length / max_speed``,
    the first hop being the node after ``graph.start`` on the shortest path (no turn for the
    start itself); inf where a target cannot be reached. One Dijkstra from the start
    (:data:`~topomap.planning.selection_kernel.path_times_kernel`). With ``is_least_only`` it
    stops once no open target can beat the best: the least time is exact (ties included), the
    others may be inf.
    """
    if not (max_speed_mps > 0 and max_turn_radps > 0):
        raise ValueError(
            f"max_speed_mps={max_speed_mps} and max_turn_radps={max_turn_radps} must be > 0"
        )
    adjacency = graph.adjacency
    targets = np.asarray(targets, dtype=np.int64)
    is_target = np.zeros(adjacency.num_nodes, dtype=bool)
    is_target[targets] = True
    times = path_times_kernel(
        adjacency.indptr,
        adjacency.indices,
        adjacency.weights_m,
        adjacency.positions_m,
        graph.start,
        is_target,
        np.asarray(xy_m, dtype=np.float64)[:2].copy(),
        float(yaw_rad),
        float(max_speed_mps),
        float(max_turn_radps),
        is_least_only,
    )
    chosen: FloatArray = times[targets]
    return chosen


def frontier_clusters(cells: IndexArray, tile_cells: int = CLUSTER_TILE_CELLS) -> IndexArray:
    """Cluster labels (c,), 0.., of frontier ``cells`` (c, 2): 8-connected within one tile.

    Labels are numbered in order of each cluster's first cell in ``cells``.
    """
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    c = len(cells)
    if c == 0:
        return np.zeros(0, dtype=np.int64)
    low = cells.min(axis=0) - 1
    span = int(cells[:, 1].max() - low[1] + 2)
    keys = (cells[:, 0] - low[0]) * span + (cells[:, 1] - low[1])
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    tiles = np.floor_divide(cells, tile_cells)
    rows: list[IndexArray] = []
    cols: list[IndexArray] = []
    # Half the 8 neighbours (edges are undirected), and the cell itself for repeated cells.
    for di, dj in ((0, 0), (0, 1), (1, -1), (1, 0), (1, 1)):
        wanted = keys + di * span + dj
        at = np.minimum(np.searchsorted(sorted_keys, wanted), c - 1)
        other = order[at]
        is_edge = (sorted_keys[at] == wanted) & np.all(tiles[other] == tiles, axis=1)
        rows.append(np.flatnonzero(is_edge))
        cols.append(other[is_edge])
    a, b = np.concatenate(rows), np.concatenate(cols)
    graph = csr_matrix((np.ones(len(a)), (a, b)), shape=(c, c))
    _, labels = connected_components(graph, directed=False)
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    renumbered: IndexArray = np.argsort(np.argsort(first)).astype(np.int64)[inverse.reshape(-1)]
    return renumbered


def open_tour(first_s: FloatArray, between_s: FloatArray) -> IndexArray:
    """The visiting order (n,) of n clusters from the robot: greedy, then 2-opt.

    Args:
        first_s: (n,) time from the robot to each cluster.
        between_s: (n, n) symmetric times between clusters.
    """
    first = np.ascontiguousarray(first_s, dtype=np.float64)
    between = np.ascontiguousarray(between_s, dtype=np.float64)
    if len(first) == 0:
        return np.zeros(0, dtype=np.int64)
    return open_tour_kernel(first, between)


def tour_choice(
    topo: TopoMap,
    graph: SelectionGraph,
    candidates: IndexArray,
    path_s: FloatArray,
    max_speed_mps: float,
) -> int:
    """Position in ``candidates`` (c,) to head for: in the tour's first cluster, least path time.

    Args:
        topo: the map (candidate positions, the frontier grid).
        graph: start and λ, R.
        candidates: (c,) reachable frontier nodes, c >= 1.
        path_s: (c,) their :func:`path_times_s` from the robot.
        max_speed_mps: speed of the straight legs between clusters.
    """
    grid = map_grid(topo, graph.frontiers, GridExtent.ZONE)
    if grid is None:
        raise ValueError("tour_choice needs a map with a visited node")
    xy = topo.positions[candidates, :2]
    labels = frontier_clusters(grid.cells_of(xy))
    count = int(labels.max()) + 1
    first = np.full(count, np.inf)
    np.minimum.at(first, labels, path_s)
    sizes = np.bincount(labels, minlength=count).astype(np.float64)
    centroids = np.stack(
        [np.bincount(labels, xy[:, axis], minlength=count) / sizes for axis in range(2)], axis=1
    )
    between = np.linalg.norm(centroids[:, None, :] - centroids[None, :, :], axis=2) / max_speed_mps
    head = int(open_tour(first, between)[0])
    in_head = np.flatnonzero(labels == head)
    return int(in_head[int(np.argmin(path_s[in_head]))])
