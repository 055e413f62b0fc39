"""The batch path: node selection and one-shot map building from node poses."""

from __future__ import annotations

import itertools
import logging
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from topomap.config import FrontierConfig, MapConfig
from topomap.errors import MapInputError
from topomap.frontiers import (
    HEIGHT_NEIGHBOURS,
    FrontierGrid,
    GridExtent,
    find_frontiers,
    frontier_heights,
    frontier_points,
)
from topomap.geometry.camera import CameraModel
from topomap.graph.values import (
    _DRIVEN,
    _FRONTIER,
    _FRONTIER_NODE,
    _IDENTITY_XYZW,
    _NEIGHBOUR,
    _STATE_OF_KIND,
    _VISIBILITY_OF_FLAGS,
    _VISITED,
    BoolArray,
    BuiltMap,
    FloatArray,
    IndexArray,
    VisibilityTable,
    _check_poses,
    _check_positions,
)
from topomap.graph.visibility import (
    _sightings,
)
from topomap.model import TopoMap

logger = logging.getLogger(__name__)


def select_nodes(
    positions_m: FloatArray, spacing_m: float, eligible: BoolArray | None = None
) -> IndexArray:
    """Indices of the samples that become nodes: one each time the robot is d metres away.

    The first eligible sample is a node; after it, the first eligible sample whose horizontal
    straight-line distance from the last node is >= ``spacing_m``. Measuring from the last node
    rather than summing the path keeps a stationary receiver's GPS jitter from making nodes.

    Args:
        positions_m: (T, 3) sample positions in time order, map-frame metres.
        spacing_m: d.
        eligible: (T,) whether a sample may be a node (e.g. it has every camera's image);
            all when None.

    Returns:
        (K,) ascending sample indices.

    Raises:
        MapInputError: when the shapes disagree or a position is not finite.
    """
    positions = _check_positions(positions_m, "positions_m")
    if not spacing_m > 0:
        raise MapInputError(f"spacing_m={spacing_m!r} must be > 0")
    if eligible is None:
        candidates = np.arange(len(positions), dtype=np.int64)
    else:
        mask = np.asarray(eligible, dtype=bool)
        if mask.shape != (len(positions),):
            raise MapInputError(f"eligible has shape {mask.shape}, expected ({len(positions)},)")
        candidates = np.flatnonzero(mask).astype(np.int64)
    if len(candidates) == 0:
        return candidates
    xy = positions[candidates, :2]
    spacing_sq = spacing_m * spacing_m
    chosen = [0]
    last = xy[0]
    start, window = 1, 32
    while start < len(xy):
        block = xy[start : start + window] - last
        far = np.flatnonzero(block[:, 0] * block[:, 0] + block[:, 1] * block[:, 1] >= spacing_sq)
        if len(far):
            node = start + int(far[0])
            chosen.append(node)
            last = xy[node]
            window = max(32, 2 * (node - start + 1))
            start = node + 1
        else:
            start += window
            window = min(2 * window, 1 << 16)
    return candidates[np.asarray(chosen, dtype=np.int64)]


def build_map(
    positions_m: FloatArray,
    orientations_xyzw: FloatArray,
    stamps_ns: npt.NDArray[np.int64],
    config: MapConfig,
    cameras: Sequence[CameraModel],
    *,
    segments: npt.NDArray[np.int64] | None = None,
    frontiers: FrontierConfig | None = None,
    extent: GridExtent = GridExtent.ZONE,
) -> BuiltMap:
    """The map of nodes at the given poses (already selected, e.g. by :func:`select_nodes`).

    Args:
        positions_m: (N, 3) node positions, map-frame ENU metres, in time order.
        orientations_xyzw: (N, 4) quaternions of ``T_world_robot``.
        stamps_ns: (N,) node times.
        config: d and r.
        cameras: the robot's cameras; row ``camera`` of the visibility table indexes them.
        segments: (N,) recording of each node; consecutive nodes are DRIVEN-linked only
            within one. None means a single recording.
        frontiers: when given, add the frontier nodes of the occupancy grid and their edges.
        extent: which cells make up the frontier grid.

    Returns:
        The map, in canonical order, with its visibility rows.

    Raises:
        MapInputError: when the arrays disagree in length or hold non-finite values.
    """
    positions, orientations, stamps, segment_ids = _check_poses(
        positions_m, orientations_xyzw, stamps_ns, segments
    )
    n = len(positions)
    if n == 0:
        return BuiltMap(topo=TopoMap.empty(), visibility=VisibilityTable.empty())
    xy = positions[:, :2]
    tree = cKDTree(xy)
    pairs = tree.query_pairs(config.neighbour_radius_m, output_type="ndarray").astype(np.int64)
    consecutive = np.flatnonzero(segment_ids[1:] == segment_ids[:-1]).astype(np.int64)
    driven = np.stack([consecutive, consecutive + 1], axis=1)
    keys = np.concatenate([pairs[:, 1] * n + pairs[:, 0], driven[:, 1] * n + driven[:, 0]])
    keys.sort()  # (b, a) order; np.union1d would hash, which is slower here
    is_first = np.ones(len(keys), dtype=bool)
    is_first[1:] = keys[1:] != keys[:-1]
    keys = keys[is_first]
    edges = np.stack([keys % n, keys // n], axis=1)
    is_driven = (edges[:, 1] - edges[:, 0] == 1) & (
        segment_ids[edges[:, 0]] == segment_ids[edges[:, 1]]
    )
    kinds = np.where(is_driven, _DRIVEN, _NEIGHBOUR)

    all_positions = positions
    node_kinds = np.full(n, _VISITED, dtype=np.int8)
    frontier_edges = np.zeros((0, 2), dtype=np.int64)
    if frontiers is not None:
        grid = FrontierGrid.around(xy[0], frontiers, extent)
        cells = find_frontiers(xy, grid)
        _, nearest = tree.query(grid.centres_of(cells), k=min(HEIGHT_NEIGHBOURS, n))
        near = xy[np.asarray(nearest, dtype=np.int64).reshape(len(cells), -1)]
        centres = frontier_points(grid, cells, near, frontiers.inset_m)
        heights = frontier_heights(centres, positions, tree, HEIGHT_NEIGHBOURS)
        frontier_positions = np.column_stack([centres, heights])
        partners = tree.query_ball_point(centres, config.neighbour_radius_m, return_sorted=True)
        counts = np.fromiter((len(p) for p in partners), dtype=np.int64, count=len(partners))
        visited_ends = np.fromiter(itertools.chain.from_iterable(partners), np.int64, counts.sum())
        frontier_ends = np.repeat(np.arange(n, n + len(cells), dtype=np.int64), counts)
        frontier_edges = np.stack([visited_ends, frontier_ends], axis=1)
        all_positions = np.concatenate([positions, frontier_positions])
        node_kinds = np.concatenate([node_kinds, np.full(len(cells), _FRONTIER_NODE, np.int8)])
    edges = np.concatenate([edges, frontier_edges])
    kinds = np.concatenate([kinds, np.full(len(frontier_edges), _FRONTIER)]).astype(np.int8)

    num_frontier = len(all_positions) - n
    all_orientations = np.concatenate([orientations, np.tile(_IDENTITY_XYZW, (num_frontier, 1))])
    # Only visited nodes view: a is always visited (a < b and frontier nodes come last).
    is_b_viewer = node_kinds[edges[:, 1]] == _VISITED
    viewers = np.concatenate([edges[:, 0], edges[is_b_viewer, 1]])
    targets = np.concatenate([edges[:, 1], edges[is_b_viewer, 0]])
    visibility, seen = _sightings(viewers, targets, all_positions, all_orientations, cameras)
    sees = np.zeros((len(edges), 2), dtype=np.int64)
    sees[:, 0] = seen[: len(edges)]
    sees[is_b_viewer, 1] = seen[len(edges) :]
    topo = TopoMap(
        positions=all_positions,
        orientations=all_orientations,
        node_kinds=node_kinds,
        stamps_ns=np.concatenate([stamps, np.full(num_frontier, -1, np.int64)]),
        edges=edges,
        edge_kinds=kinds,
        edge_states=_STATE_OF_KIND[kinds],
        edge_visibility=_VISIBILITY_OF_FLAGS[2 * sees[:, 0] + sees[:, 1]],
    )
    logger.debug(
        "built map of %d nodes (%d frontier), %d edges, %d visibility rows",
        topo.num_nodes, num_frontier, topo.num_edges, len(visibility),
    )  # fmt: skip
    return BuiltMap(topo=topo, visibility=visibility)
