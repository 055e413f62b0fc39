"""Occupancy grid of λ cells around the start, and the frontier cells it yields (paper Sec. III-D).

The lattice of square cells of side λ (``FrontierConfig.cell_size_m``) is anchored at the map's
first visited node (the visited node with the lowest index), at ``start_xy``: cell ``(i, j)``
covers ``[x0 + iλ, x0 + (i + 1)λ) x [y0 + jλ, y0 + (j + 1)λ)`` with
``x0 = start_x - Rλ/2`` and ``y0 = start_y - Rλ/2`` (R = ``FrontierConfig.zone_cells``). A cell
is *occupied* when a visited node lies in it, and a *frontier* when it is free, inside the grid,
and has an occupied neighbour (8-neighbourhood when ``diagonal_neighbours``, else 4).

Which cells are "inside the grid" is the :class:`GridExtent`: the paper's R x R zone, or the
bounding box of the visited nodes padded by one cell. The second is for step-1 maps built from
long recordings that leave the zone. Its cells lie on the same lattice, so a cell keeps its
identity as the map grows; since every neighbour of an occupied cell lies within one cell of
the bounding box, it amounts to a grid without bounds.

Distances and cells use the horizontal (x, y) coordinates only: GPS altitude is noisy.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from enum import Enum

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from topomap.config import FrontierConfig
from topomap.model import TopoMap
from topomap.spatial import nearest_of

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

HEIGHT_NEIGHBOURS = 4
"""k: a frontier node's height is interpolated from this many nearest visited nodes."""

_TIE_TOLERANCE = 1e-9

_OFFSETS_4 = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.int64)
_OFFSETS_8 = np.array(
    [[-1, -1], [-1, 0], [-1, 1], [0, -1], [0, 1], [1, -1], [1, 0], [1, 1]], dtype=np.int64
)


class GridExtent(Enum):
    """Which cells of the lattice make up the occupancy grid."""

    ZONE = "zone"
    """The paper's R x R cells centred on the first visited node."""
    VISITED = "visited"
    """The bounding box of the visited nodes padded by one cell (no fixed bound)."""


@dataclass(frozen=True, slots=True)
class FrontierGrid:
    """The lattice of occupancy cells and the part of it that is the grid."""

    origin_xy_m: FloatArray
    """(2,) corner (x0, y0) of cell (0, 0), map-frame metres."""
    cell_size_m: float
    """λ."""
    zone_cells: int | None
    """R for :attr:`GridExtent.ZONE` (cells 0..R-1 on each axis); None for ``VISITED``."""
    diagonal_neighbours: bool
    """Whether cells touching at a corner are neighbours."""

    @classmethod
    def around(
        cls, start_xy_m: FloatArray, config: FrontierConfig, extent: GridExtent = GridExtent.ZONE
    ) -> FrontierGrid:
        """The grid of ``config`` for a map whose first visited node is at ``start_xy_m`` (2,)."""
        start = np.asarray(start_xy_m, dtype=np.float64).reshape(-1)[:2]
        origin = start - config.zone_size_m / 2.0
        origin.flags.writeable = False
        return cls(
            origin_xy_m=origin,
            cell_size_m=config.cell_size_m,
            zone_cells=config.zone_cells if extent is GridExtent.ZONE else None,
            diagonal_neighbours=config.diagonal_neighbours,
        )

    @property
    def offsets(self) -> IndexArray:
        """(8, 2) or (4, 2) cell offsets of a cell's neighbours."""
        return _OFFSETS_8 if self.diagonal_neighbours else _OFFSETS_4

    def cells_of(self, xy_m: FloatArray) -> IndexArray:
        """Cells (n, 2) holding the points ``xy_m`` (n, 2+); only the first two columns are used."""
        xy = np.atleast_2d(np.asarray(xy_m, dtype=np.float64))[:, :2]
        cells: IndexArray = np.floor((xy - self.origin_xy_m) / self.cell_size_m).astype(np.int64)
        return cells

    def centres_of(self, cells: IndexArray) -> FloatArray:
        """Centres (m, 2) of ``cells`` (m, 2), map-frame metres."""
        centres: FloatArray = self.origin_xy_m + (np.asarray(cells) + 0.5) * self.cell_size_m
        return centres

    def contains(self, cells: IndexArray) -> BoolArray:
        """(m,) whether each of ``cells`` (m, 2) is inside the grid."""
        cells = np.asarray(cells).reshape(-1, 2)
        if self.zone_cells is None:
            return np.ones(len(cells), dtype=bool)
        i, j, size = cells[:, 0], cells[:, 1], self.zone_cells
        # Per column: np.all(..., axis=1) is numpy's slow reduction over rows of two.
        inside: BoolArray = (i >= 0) & (i < size) & (j >= 0) & (j < size)
        return inside


def find_frontiers(visited_xy_m: FloatArray, grid: FrontierGrid) -> IndexArray:
    """Frontier cells of the visited nodes at ``visited_xy_m`` (n, 2+), from scratch.

    Returns:
        (f, 2) cells, sorted by (i, j); never an occupied cell, never outside the grid.
    """
    if len(visited_xy_m) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    cells = grid.cells_of(visited_xy_m)
    cells = cells[grid.contains(cells)]
    if len(cells) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    mask = frontier_mask(cells, grid)
    if mask is not None:
        on_lattice: IndexArray = np.argwhere(mask).astype(np.int64)  # row-major: (i, j) order
        return on_lattice
    # Cells as int64 keys in (i, j) order, on a lattice one cell wider than the occupied box.
    low = cells.min(axis=0) - 1
    span = int(cells[:, 1].max() - low[1] + 2)
    occupied = np.unique((cells[:, 0] - low[0]) * span + (cells[:, 1] - low[1]))
    steps = grid.offsets[:, 0] * span + grid.offsets[:, 1]
    around = np.unique((occupied[:, None] + steps[None, :]).reshape(-1))
    around = around[~np.isin(around, occupied, assume_unique=True)]
    frontier = np.stack([around // span + low[0], around % span + low[1]], axis=1)
    inside: IndexArray = frontier[grid.contains(frontier)]
    return inside


DENSE_GRID_CELLS = 1 << 22
"""A bounded grid of at most this many cells finds its frontiers on a dense boolean lattice."""


def frontier_mask(occupied_cells: IndexArray, grid: FrontierGrid) -> BoolArray | None:
    """(R, R) True at the frontier cells of ``occupied_cells`` (n, 2), all inside ``grid``.

    Dense: O(n + R²) with no sort, against the O(n log n) of the keyed sets that
    :func:`find_frontiers` falls back on. None where the grid is unbounded (``VISITED``) or has
    more than :data:`DENSE_GRID_CELLS` cells.
    """
    size = grid.zone_cells
    if size is None or size * size > DENSE_GRID_CELLS:
        return None
    occupied = np.zeros((size + 2, size + 2), dtype=bool)  # one free cell of padding around
    occupied[occupied_cells[:, 0] + 1, occupied_cells[:, 1] + 1] = True
    near = np.zeros((size, size), dtype=bool)
    for di, dj in grid.offsets:  # symmetric: x is next to an occupied cell if x + offset is
        near |= occupied[1 + di : size + 1 + di, 1 + dj : size + 1 + dj]
    mask: BoolArray = near & ~occupied[1:-1, 1:-1]
    return mask


def is_cell_in(cells: IndexArray, of: IndexArray) -> BoolArray:
    """(m,) whether each of ``cells`` (m, 2) is one of the cells ``of`` (p, 2)."""
    if len(cells) == 0 or len(of) == 0:
        return np.zeros(len(cells), dtype=bool)
    both = np.concatenate([cells, of])
    low = both.min(axis=0)
    span = int(both[:, 1].max() - low[1] + 1)
    keys = (cells[:, 0] - low[0]) * span + (cells[:, 1] - low[1])
    keys_of = (of[:, 0] - low[0]) * span + (of[:, 1] - low[1])
    found: BoolArray = np.isin(keys, keys_of)
    return found


class OccupancyGrid:
    """Per-cell counts of visited nodes, updated as nodes are added, and the active frontiers.

    Adding a node touches its own cell and, when that cell becomes occupied, its neighbours:
    O(1) work per node. Occupancy only grows, so the frontier set is kept exactly.
    Visited nodes outside the grid occupy nothing.
    """

    def __init__(self, grid: FrontierGrid) -> None:
        """Create an empty occupancy grid over ``grid``."""
        self.grid = grid
        self._counts: dict[tuple[int, int], int] = {}
        self._frontier: set[tuple[int, int]] = set()
        self._offsets = [(int(di), int(dj)) for di, dj in grid.offsets]

    def _inside(self, i: int, j: int) -> bool:
        r = self.grid.zone_cells
        return r is None or (0 <= i < r and 0 <= j < r)

    def add(self, visited_xy_m: FloatArray) -> None:
        """Count visited nodes at ``visited_xy_m`` (n, 2+) in their cells."""
        for i, j in self.grid.cells_of(np.atleast_2d(visited_xy_m)).tolist():
            if not self._inside(i, j):
                continue
            count = self._counts.get((i, j), 0)
            self._counts[(i, j)] = count + 1
            if count:
                continue
            self._frontier.discard((i, j))
            for di, dj in self._offsets:
                cell = (i + di, j + dj)
                if cell not in self._counts and self._inside(*cell):
                    self._frontier.add(cell)

    def count(self, cell: tuple[int, int]) -> int:
        """Number of visited nodes counted in ``cell``."""
        return self._counts.get(cell, 0)

    def is_frontier(self, cell: tuple[int, int]) -> bool:
        """Whether ``cell`` is an active frontier cell."""
        return cell in self._frontier

    def frontier_cells(self) -> IndexArray:
        """(f, 2) active frontier cells, sorted by (i, j), as :func:`find_frontiers` gives."""
        if not self._frontier:
            return np.zeros((0, 2), dtype=np.int64)
        return np.array(sorted(self._frontier), dtype=np.int64)

    def occupied_cells(self) -> IndexArray:
        """(o, 2) occupied cells, sorted by (i, j)."""
        if not self._counts:
            return np.zeros((0, 2), dtype=np.int64)
        return np.array(sorted(self._counts), dtype=np.int64)


def interpolate_height(distances_m: FloatArray, heights_m: FloatArray) -> float:
    """Inverse-distance-squared weighted mean of ``heights_m`` (k,) at ``distances_m`` (k,).

    A point closer than 1 mm to one of them takes that height.
    """
    if len(distances_m) == 0:
        raise ValueError("interpolate_height needs at least one neighbour")
    return float(
        _interpolate_heights(np.reshape(distances_m, (1, -1)), np.reshape(heights_m, (1, -1)))[0]
    )


def _interpolate_heights(distances_m: FloatArray, heights_m: FloatArray) -> FloatArray:
    """Row-wise :func:`interpolate_height` of (m, k) distances and heights, (m,)."""
    nearest = np.argmin(distances_m, axis=1)
    rows = np.arange(len(distances_m))
    is_at_node = distances_m[rows, nearest] < 1e-3
    weights = 1.0 / np.square(np.where(is_at_node[:, None], 1.0, distances_m))
    blended = (weights * heights_m).sum(axis=1) / weights.sum(axis=1)
    heights: FloatArray = np.where(is_at_node, heights_m[rows, nearest], blended)
    return heights


def frontier_heights(
    centres_xy_m: FloatArray,
    visited_positions_m: FloatArray,
    visited_tree: cKDTree,
    k: int = HEIGHT_NEIGHBOURS,
) -> FloatArray:
    """Heights (m,) of frontier nodes at ``centres_xy_m`` (m, 2) from the visited nodes.

    Args:
        centres_xy_m: horizontal positions of the frontier nodes.
        visited_positions_m: (n, 3) visited node positions, n >= 1.
        visited_tree: ``cKDTree`` over ``visited_positions_m[:, :2]``.
        k: how many nearest visited nodes (ties broken by lower index) to interpolate from.
    """
    m, n = len(centres_xy_m), len(visited_positions_m)
    if m == 0:
        return np.zeros(0)
    k = min(k, n)
    extra = min(n, k + 4)
    _, found = visited_tree.query(centres_xy_m, k=extra)
    candidates = np.asarray(found, dtype=np.int64).reshape(m, extra)
    delta = visited_positions_m[candidates, :2] - centres_xy_m[:, None, :]
    distances = np.hypot(delta[..., 0], delta[..., 1])  # (m, extra), as nearest_of computes them
    order = np.lexsort((candidates, distances), axis=1)[:, :k]
    chosen = np.take_along_axis(candidates, order, axis=1)
    chosen_distances = np.take_along_axis(distances, order, axis=1)
    heights = _interpolate_heights(chosen_distances, visited_positions_m[chosen, 2])
    # Where every candidate ties with the k-th nearest, more ties may lie beyond: rank them all.
    kth = chosen_distances[:, -1]
    is_crowded = (distances.max(axis=1) <= kth * (1.0 + _TIE_TOLERANCE) + _TIE_TOLERANCE) & (
        extra < n
    )
    visited_xy = visited_positions_m[:, :2]
    for row in np.flatnonzero(is_crowded).tolist():
        radius = float(kth[row]) * (1.0 + _TIE_TOLERANCE) + _TIE_TOLERANCE
        ball = np.asarray(visited_tree.query_ball_point(centres_xy_m[row], radius), np.int64)
        near, near_distances = nearest_of(visited_xy, ball, centres_xy_m[row], k)
        heights[row] = interpolate_height(near_distances, visited_positions_m[near, 2])
    return heights


def map_grid(
    topo: TopoMap, config: FrontierConfig, extent: GridExtent = GridExtent.ZONE
) -> FrontierGrid | None:
    """The frontier grid of ``topo`` (anchored at its first visited node); None without one."""
    visited = np.flatnonzero(topo.visited_mask)
    if len(visited) == 0:
        return None
    return FrontierGrid.around(topo.positions[visited[0], :2], config, extent)


def active_frontier_nodes(
    topo: TopoMap, config: FrontierConfig, extent: GridExtent = GridExtent.ZONE
) -> IndexArray:
    """Indices (f,), ascending, of the frontier nodes of ``topo`` whose cell is a frontier now.

    A cell's frontier node is its newest (highest index) one: an older node of the same cell was
    retired for a new candidate point (:func:`next_frontier_point`). A frontier node whose cell
    has since become occupied (or that lies outside the grid) stays in the map but is not
    active. Planners and stores use this to agree on the frontier set.
    """
    grid = map_grid(topo, config, extent)
    if grid is None:
        return np.zeros(0, dtype=np.int64)
    frontier_nodes = np.flatnonzero(topo.frontier_mask)
    if len(frontier_nodes) == 0:
        return np.zeros(0, dtype=np.int64)
    node_cells = grid.cells_of(topo.positions[frontier_nodes])
    occupied = grid.cells_of(topo.positions[topo.visited_mask])
    occupied = occupied[grid.contains(occupied)]
    mask = frontier_mask(occupied, grid) if len(occupied) else None
    if mask is not None:
        inside = grid.contains(node_cells)
        is_active = np.zeros(len(frontier_nodes), dtype=bool)
        is_active[inside] = mask[node_cells[inside, 0], node_cells[inside, 1]]
    else:
        cells = find_frontiers(topo.positions[topo.visited_mask], grid)
        if len(cells) == 0:
            return np.zeros(0, dtype=np.int64)
        is_active = is_cell_in(node_cells, cells)
    is_newest = np.zeros(len(frontier_nodes), dtype=bool)
    is_newest[newest_per_cell(node_cells)] = True
    active: IndexArray = frontier_nodes[is_active & is_newest].astype(np.int64)
    return active


def newest_per_cell(cells: IndexArray) -> IndexArray:
    """Positions (u,), ascending, of the last row of each distinct cell in ``cells`` (m, 2)."""
    if len(cells) == 0:
        return np.zeros(0, dtype=np.int64)
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    low = cells.min(axis=0)
    keys = (cells[:, 0] - low[0]) * int(cells[:, 1].max() - low[1] + 1) + (cells[:, 1] - low[1])
    _, first = np.unique(keys[::-1], return_index=True)  # int keys: no row-wise unique
    last: IndexArray = np.sort(len(cells) - 1 - first).astype(np.int64)
    return last


def inset_bounds(grid: FrontierGrid, cell: IndexArray, inset_m: float) -> FloatArray:
    """(2, 2) rows (low, high) of the square inset ``inset_m`` (at most λ/2) inside ``cell``.

    The inset is at least a micrometre per metre of λ, so the square lies inside the half-open
    cell.
    """
    inset = min(max(inset_m, 1e-6 * grid.cell_size_m), grid.cell_size_m / 2.0)
    low = grid.origin_xy_m + np.asarray(cell, dtype=np.float64).reshape(2) * grid.cell_size_m
    bounds: FloatArray = np.stack([low + inset, low + grid.cell_size_m - inset])
    return bounds


def frontier_points(
    grid: FrontierGrid, cells: IndexArray, near_xy_m: FloatArray, inset_m: float
) -> FloatArray:
    """First frontier-node points (m, 2) of ``cells`` (m, 2): nearest the visited nodes, inset.

    Each is the point of the cell's inset square (:func:`inset_bounds`) nearest to the visited
    nodes: the side of the cell the robot comes from, where the ground is most likely drivable.
    With ``inset_m >= λ/2`` every point is the cell's centre.

    Args:
        grid: the lattice.
        cells: the frontier cells.
        near_xy_m: (m, k, 2+) for each cell, k >= 1 visited nodes nearest its centre (for
            instance the k = :data:`HEIGHT_NEIGHBOURS` its height comes from); the one nearest to
            the inset square decides.
        inset_m: distance of the square from the cell's border.
    """
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    if len(cells) == 0:
        return np.zeros((0, 2))
    near = np.asarray(near_xy_m, dtype=np.float64).reshape(len(cells), -1, near_xy_m.shape[-1])
    near = near[..., :2]
    # At least a micrometre per metre of λ: a point on the upper border would be the next cell's.
    inset = min(max(inset_m, 1e-6 * grid.cell_size_m), grid.cell_size_m / 2.0)
    low = grid.origin_xy_m + cells * grid.cell_size_m + inset  # (m, 2)
    high = grid.origin_xy_m + (cells + 1) * grid.cell_size_m - inset
    clamped = np.clip(near, low[:, None, :], high[:, None, :])  # (m, k, 2)
    gap = np.linalg.norm(clamped - near, axis=2)  # (m, k)
    best = np.argmin(gap, axis=1)
    points: FloatArray = clamped[np.arange(len(cells)), best]
    return points


def nearest_visited_xy(
    visited_xy_m: FloatArray, cells: IndexArray, grid: FrontierGrid
) -> FloatArray:
    """(m, k, 2) the k = min(:data:`HEIGHT_NEIGHBOURS`, n) visited nodes nearest each cell's centre.

    Args:
        visited_xy_m: (n, 2+) visited node positions, n >= 1.
        cells: (m, 2) cells.
        grid: the lattice.
    """
    visited = np.atleast_2d(np.asarray(visited_xy_m, dtype=np.float64))[:, :2]
    if len(visited) == 0:
        raise ValueError("nearest_visited_xy needs at least one visited node")
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    k = min(HEIGHT_NEIGHBOURS, len(visited))
    _, found = cKDTree(visited).query(grid.centres_of(cells), k=k)
    near: FloatArray = visited[np.asarray(found, dtype=np.int64).reshape(len(cells), k)]
    return near


def next_frontier_point(
    grid: FrontierGrid,
    cell: IndexArray,
    visited_xy_m: FloatArray,
    tried_xy_m: FloatArray,
    inset_m: float,
    border_inset_m: float,
) -> FloatArray | None:
    """The next candidate point (2,) of ``cell`` after the points ``tried_xy_m`` (t, 2) failed.

    Candidates, in order: the :func:`frontier_points` point; the same nearest point at only
    ``border_inset_m`` from the border (where just a strip along the cell's side is drivable);
    then the four corners and the centre of the cell's inset square, nearest to the visited
    nodes (n, 2+) first. A candidate closer than a quarter of the square's side (at least 1 cm)
    to a tried point is skipped. None when every candidate was tried.
    """
    cell = np.asarray(cell, dtype=np.int64).reshape(1, 2)
    low, high = inset_bounds(grid, cell[0], inset_m)
    corners = np.array([[low[0], low[1]], [low[0], high[1]], [high[0], low[1]], [high[0], high[1]]])
    near = nearest_visited_xy(visited_xy_m, cell, grid)
    first = frontier_points(grid, cell, near, inset_m)
    edge = frontier_points(grid, cell, near, min(inset_m, border_inset_m))
    candidates = np.concatenate([first, edge, corners, (low + high)[None, :] / 2.0])
    visited = np.atleast_2d(np.asarray(visited_xy_m, dtype=np.float64))[:, :2]
    distance, _ = cKDTree(visited).query(candidates)
    order = np.argsort(np.asarray(distance), kind="stable")
    order = np.concatenate([[0, 1], order[order > 1]])  # the nearest points lead
    tried = np.asarray(tried_xy_m, dtype=np.float64).reshape(-1, 2)
    separation_m = max(0.25 * float(high[0] - low[0]), 0.01)
    for index in order.tolist():
        point = candidates[index]
        if len(tried) == 0 or np.min(np.linalg.norm(tried - point, axis=1)) >= separation_m:
            out: FloatArray = point.copy()
            return out
    return None
