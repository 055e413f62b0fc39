"""The incremental path: a map that grows node by node, for the explorer and new recordings."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Generic

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from topomap.config import FrontierConfig, MapConfig
from topomap.errors import ConfigError
from topomap.frontiers import (
    HEIGHT_NEIGHBOURS,
    FrontierGrid,
    GridExtent,
    OccupancyGrid,
    frontier_heights,
    frontier_points,
    interpolate_height,
    nearest_visited_xy,
    next_frontier_point,
)
from topomap.geometry.camera import CameraModel
from topomap.graph.values import (
    _BULK_FRONTIERS,
    _DRIVEN,
    _FRONTIER,
    _FRONTIER_NODE,
    _IDENTITY_XYZW,
    _NEIGHBOUR,
    _STATE_OF_KIND,
    _VISIBILITY_OF_FLAGS,
    _VISITED,
    BuiltMap,
    CodeArray,
    FloatArray,
    FrontierUpdate,
    IndexArray,
    NodeUpdate,
    VisibilityTable,
    _check_pose,
    _Scalar,
)
from topomap.graph.visibility import (
    _sightings,
)
from topomap.model import TopoMap, Visibility
from topomap.spatial import DEFAULT_BUFFER_SIZE, IncrementalKDTree

logger = logging.getLogger(__name__)


class _Rows(Generic[_Scalar]):
    """A growable array of rows of one shape and dtype (capacity doubles as it fills)."""

    def __init__(self, row_shape: tuple[int, ...], dtype: type[_Scalar]) -> None:
        self._data: npt.NDArray[_Scalar] = np.zeros((64, *row_shape), dtype=dtype)
        self._size = 0

    def __len__(self) -> int:
        return self._size

    def extend(self, rows: npt.ArrayLike) -> int:
        """Append ``rows`` (k, *row_shape) and return the index of the first."""
        new = np.asarray(rows, dtype=self._data.dtype).reshape(-1, *self._data.shape[1:])
        start, stop = self._size, self._size + len(new)
        if stop > len(self._data):
            grown = np.zeros(
                (max(stop, 2 * len(self._data)), *self._data.shape[1:]), self._data.dtype
            )
            grown[:start] = self._data[:start]
            self._data = grown
        self._data[start:stop] = new
        self._size = stop
        return start

    def append(self, row: npt.ArrayLike) -> int:
        """Append one row and return its index."""
        index = self._size
        if index == len(self._data):
            grown = np.zeros((2 * index, *self._data.shape[1:]), self._data.dtype)
            grown[:index] = self._data
            self._data = grown
        self._data[index] = row
        self._size = index + 1
        return index

    def view(self) -> npt.NDArray[_Scalar]:
        """(n, *row_shape) the rows so far; valid until the next :meth:`extend`."""
        return self._data[: self._size]


class MapBuilder:
    """Builds a map one node at a time, for the explorer and for adding recordings to a map.

    Neighbours come from incremental k-d trees (no rebuild per node) and the frontier grid keeps
    per-cell occupancy counts. Visibility is computed once per new pair, in one vectorised pass
    over the pairs added since the last :meth:`snapshot`. Adding every node of
    :func:`build_map`'s input in order, then calling :meth:`update_frontiers` once, gives
    exactly :func:`build_map`'s map.

    Frontier node identity is its cell: a cell has one frontier node at a time, its newest.
    :meth:`retry_frontiers` gives a cell whose node cannot be reached a new one at another point
    and retires the old one. When the cell becomes occupied its nodes stay in the map (their
    edges may carry human labels) and merely stop being active.
    """

    def __init__(
        self,
        config: MapConfig,
        cameras: Sequence[CameraModel],
        frontiers: FrontierConfig | None = None,
        extent: GridExtent = GridExtent.ZONE,
        buffer_size: int = DEFAULT_BUFFER_SIZE,
    ) -> None:
        """Start an empty map.

        Args:
            config: d and r.
            cameras: the robot's cameras, in visibility-table order.
            frontiers: the occupancy grid; None when frontiers are not wanted.
            extent: which cells make up the frontier grid.
            buffer_size: linear-buffer size of the k-d trees.
        """
        self.config = config
        self.cameras = tuple(cameras)
        self.frontiers = frontiers
        self.extent = extent
        self._positions = _Rows((3,), np.float64)
        self._orientations = _Rows((4,), np.float64)
        self._kinds = _Rows((), np.int8)
        self._stamps = _Rows((), np.int64)
        self._edges = _Rows((2,), np.int64)
        self._edge_kinds = _Rows((), np.int8)
        self._edge_states = _Rows((), np.int8)
        self._sees = _Rows((2,), np.int64)
        """(E, 2) 0/1 flags: a sees b, b sees a."""
        self._tables: list[VisibilityTable] = []
        self._pending: list[tuple[IndexArray, IndexArray, IndexArray, int]] = []
        """(viewers, targets, edges, column of ``_sees``) still to project."""
        self._visited_tree = IncrementalKDTree(buffer_size)
        self._visited_ids = _Rows((), np.int64)
        self._frontier_tree = IncrementalKDTree(buffer_size)
        self._frontier_ids = _Rows((), np.int64)
        self._occupancy: OccupancyGrid | None = None
        self._frontier_of_cell: dict[tuple[int, int], int] = {}
        """The cell's frontier node: its newest."""
        self._tried_of_cell: dict[tuple[int, int], list[int]] = {}
        """Every frontier node the cell had, oldest first."""
        self._last_visited: int | None = None

    @classmethod
    def from_built(
        cls,
        built: BuiltMap,
        config: MapConfig,
        cameras: Sequence[CameraModel],
        frontiers: FrontierConfig | None = None,
        extent: GridExtent = GridExtent.ZONE,
    ) -> MapBuilder:
        """Continue from an existing map; new nodes are appended after its nodes.

        Edges are taken over in canonical (b, a) order (re-sorted when ``built`` is not), with
        their states, so labels survive. The next :meth:`add_node` with
        ``connect_previous=True`` links to the map's last visited node.

        Raises:
            ConfigError: when the visibility rows name a camera that ``cameras`` lacks.
        """
        builder = cls(config, cameras, frontiers, extent)
        topo, table = built.topo, built.visibility
        if len(table) and int(table.camera.max()) >= len(builder.cameras):
            raise ConfigError(
                f"the map's visibility rows use camera index {int(table.camera.max())}, but only "
                f"{len(builder.cameras)} cameras were given: {[c.name for c in builder.cameras]}"
            )
        builder._positions.extend(topo.positions)
        builder._orientations.extend(topo.orientations)
        builder._kinds.extend(topo.node_kinds)
        builder._stamps.extend(topo.stamps_ns)
        order = np.lexsort((topo.edges[:, 0], topo.edges[:, 1]))
        builder._edges.extend(topo.edges[order])
        builder._edge_kinds.extend(topo.edge_kinds[order])
        builder._edge_states.extend(topo.edge_states[order])
        codes = topo.edge_visibility[order]
        a_sees = np.isin(codes, [Visibility.BIDIRECTIONAL.code, Visibility.A_TO_B.code])
        b_sees = np.isin(codes, [Visibility.BIDIRECTIONAL.code, Visibility.B_TO_A.code])
        builder._sees.extend(np.stack([a_sees, b_sees], axis=1))
        builder._tables.append(table.sorted())
        visited = np.flatnonzero(topo.visited_mask).astype(np.int64)
        builder._visited_tree.insert_many(topo.positions[visited, :2])
        builder._visited_ids.extend(visited)
        frontier_nodes = np.flatnonzero(topo.frontier_mask).astype(np.int64)
        builder._frontier_tree.insert_many(topo.positions[frontier_nodes, :2])
        builder._frontier_ids.extend(frontier_nodes)
        if len(visited):
            builder._last_visited = int(visited[-1])
            if frontiers is not None:
                grid = FrontierGrid.around(topo.positions[visited[0], :2], frontiers, extent)
                builder._occupancy = OccupancyGrid(grid)
                builder._occupancy.add(topo.positions[visited])
                cells = grid.cells_of(topo.positions[frontier_nodes]).tolist()
                for node, (i, j) in zip(frontier_nodes.tolist(), cells, strict=True):
                    builder._frontier_of_cell[(i, j)] = node  # ascending: the newest wins
                    builder._tried_of_cell.setdefault((i, j), []).append(node)
        return builder

    @property
    def num_nodes(self) -> int:
        """Nodes so far, visited and frontier."""
        return len(self._positions)

    @property
    def num_edges(self) -> int:
        """Edges so far."""
        return len(self._edges)

    @property
    def occupancy(self) -> OccupancyGrid | None:
        """The frontier occupancy grid; None before the first visited node or without frontiers."""
        return self._occupancy

    def add_node(
        self,
        position_m: FloatArray,
        orientation_xyzw: FloatArray,
        stamp_ns: int,
        *,
        connect_previous: bool = True,
    ) -> NodeUpdate:
        """Add a visited node and its edges to the nodes (visited and frontier) within r.

        Args:
            position_m: (3,) map-frame ENU metres.
            orientation_xyzw: (4,) unit quaternion of ``T_world_robot``.
            stamp_ns: the node's time.
            connect_previous: join it by a DRIVEN edge to the last visited node added; False for
                the first node of a new recording.

        Raises:
            MapInputError: when the pose is not finite or the quaternion not a unit one.
        """
        position, orientation = _check_pose(position_m, orientation_xyzw)
        xy = position[:2]
        radius = self.config.neighbour_radius_m
        node = self.num_nodes
        visited = self._visited_ids.view()[self._visited_tree.query_radius(xy, radius)]
        previous = self._last_visited if connect_previous else None
        if previous is not None and (len(visited) == 0 or visited[-1] != previous):
            # The previous node is the newest visited one, so it sorts last.
            visited = np.append(visited, previous)
        frontier = self._frontier_ids.view()[self._frontier_tree.query_radius(xy, radius)]
        kinds = np.full(len(visited) + len(frontier), _NEIGHBOUR, dtype=np.int8)
        if previous is not None:
            kinds[len(visited) - 1] = _DRIVEN
        partners = visited
        if len(frontier):
            kinds[len(visited) :] = _FRONTIER
            partners = np.concatenate([visited, frontier])
            order = np.argsort(partners, kind="stable")
            partners, kinds = partners[order], kinds[order]
        self._positions.append(position)
        self._orientations.append(orientation)
        self._kinds.append(_VISITED)
        self._stamps.append(stamp_ns)
        first = self._append_edges(partners, node, kinds)
        edges = np.arange(first, self.num_edges, dtype=np.int64)
        # The new node looks at every partner; visited partners look back at it.
        self._pending.append((np.full(len(partners), node, np.int64), partners, edges, 1))
        if len(frontier):
            is_visited = kinds != _FRONTIER
            visited_partners, visited_edges = partners[is_visited], edges[is_visited]
        else:
            visited_partners, visited_edges = partners, edges
        self._pending.append(
            (visited_partners, np.full(len(visited_partners), node, np.int64), visited_edges, 0)
        )
        self._visited_tree.insert(xy)
        self._visited_ids.append(node)
        self._last_visited = node
        if self.frontiers is not None:
            if self._occupancy is None:
                self._occupancy = OccupancyGrid(
                    FrontierGrid.around(xy, self.frontiers, self.extent)
                )
            self._occupancy.add(xy)
        return NodeUpdate(node=node, edges=edges)

    def update_frontiers(self) -> FrontierUpdate:
        """Add a frontier node for each frontier cell that has none yet, with its edges.

        A new frontier node sits at :func:`topomap.frontiers.frontier_points` (the point of the
        cell's inset square nearest the visited nodes; the centre when ``inset_m >= λ/2``), at
        the height interpolated from the nearest visited nodes, and is joined to the visited
        nodes within r.

        Raises:
            ConfigError: when the builder was made without a :class:`FrontierConfig`.
        """
        frontiers = self._require_frontiers("update_frontiers")
        none = np.zeros(0, dtype=np.int64)
        if self._occupancy is None:
            return FrontierUpdate(nodes=none, edges=none, active=none)
        grid = self._occupancy.grid
        cells = self._occupancy.frontier_cells()
        first_node, first_edge = self.num_nodes, self.num_edges
        cell_keys = [(i, j) for i, j in cells.tolist()]
        new_cells = [c for c in cell_keys if c not in self._frontier_of_cell]
        new = np.array(new_cells, dtype=np.int64).reshape(-1, 2)
        visited_ids = self._visited_ids.view()
        if len(new_cells) >= _BULK_FRONTIERS:
            visited_xy = self._positions.view()[visited_ids, :2]
            near = nearest_visited_xy(visited_xy, new, grid)
        else:
            near = np.zeros((len(new_cells), HEIGHT_NEIGHBOURS, 2))
            for k, centre in enumerate(grid.centres_of(new)):
                nearest, _ = self._visited_tree.query_nearest(centre, HEIGHT_NEIGHBOURS)
                found = self._positions.view()[visited_ids[nearest], :2]
                near[k] = found[np.minimum(np.arange(HEIGHT_NEIGHBOURS), len(found) - 1)]
        points = frontier_points(grid, new, near, frontiers.inset_m)
        self._add_frontier_nodes(new_cells, points)
        active = np.sort(np.array([self._frontier_of_cell[c] for c in cell_keys], dtype=np.int64))
        return self._frontier_growth(first_node, first_edge, active)

    def retry_frontiers(self, cells: IndexArray) -> FrontierUpdate:
        """Give each of ``cells`` (c, 2), frontier cells with a node, a new candidate node.

        The new node sits at :func:`topomap.frontiers.next_frontier_point` after the points its
        cell's frontier nodes took so far, and becomes the cell's frontier node; the old ones
        stay in the map (their edges may carry labels), retired. A cell whose candidates are
        all tried gets nothing. ``active`` of the result is empty (call :meth:`update_frontiers`
        for the frontier set).

        Raises:
            ConfigError: when the builder was made without a :class:`FrontierConfig`.
        """
        frontiers = self._require_frontiers("retry_frontiers")
        none = np.zeros(0, dtype=np.int64)
        if self._occupancy is None:
            return FrontierUpdate(nodes=none, edges=none, active=none)
        grid = self._occupancy.grid
        first_node, first_edge = self.num_nodes, self.num_edges
        visited_xy = self._positions.view()[self._visited_ids.view(), :2]
        chosen: list[tuple[int, int]] = []
        points: list[FloatArray] = []
        for i, j in np.asarray(cells, dtype=np.int64).reshape(-1, 2).tolist():
            tried = self._tried_of_cell.get((i, j), [])
            if not tried:
                continue
            tried_xy = self._positions.view()[np.array(tried, dtype=np.int64), :2]
            point = next_frontier_point(
                grid,
                np.array([i, j]),
                visited_xy,
                tried_xy,
                frontiers.inset_m,
                frontiers.border_inset_m,
            )
            if point is not None:
                chosen.append((i, j))
                points.append(point)
        self._add_frontier_nodes(chosen, np.array(points, dtype=np.float64).reshape(-1, 2))
        return self._frontier_growth(first_node, first_edge, none)

    def _frontier_growth(
        self, first_node: int, first_edge: int, active: IndexArray
    ) -> FrontierUpdate:
        """The nodes and edges added since ``first_node``/``first_edge``, and ``active``."""
        return FrontierUpdate(
            nodes=np.arange(first_node, self.num_nodes, dtype=np.int64),
            edges=np.arange(first_edge, self.num_edges, dtype=np.int64),
            active=active,
        )

    def _require_frontiers(self, caller: str) -> FrontierConfig:
        if self.frontiers is None:
            raise ConfigError(f"{caller} needs a MapBuilder made with frontiers=FrontierConfig")
        return self.frontiers

    def _add_frontier_nodes(self, cells: list[tuple[int, int]], points: FloatArray) -> None:
        """Append frontier nodes at ``points`` (m, 2) for ``cells``, joined to visited within r."""
        none = np.zeros(0, dtype=np.int64)
        radius = self.config.neighbour_radius_m
        first_node = self.num_nodes
        visited_ids = self._visited_ids.view()
        if len(cells) >= _BULK_FRONTIERS:
            # Many at once (a map continued with a new grid): one throw-away tree is faster.
            visited_positions = self._positions.view()[visited_ids]
            tree = cKDTree(visited_positions[:, :2])
            heights = frontier_heights(points, visited_positions, tree, HEIGHT_NEIGHBOURS)
            found = tree.query_ball_point(points, radius, return_sorted=True)
            partner_lists = [visited_ids[np.asarray(p, dtype=np.int64)] for p in found]
        else:
            heights = np.empty(len(cells))
            partner_lists = []
            for k, point in enumerate(points):
                nearest, distances = self._visited_tree.query_nearest(point, HEIGHT_NEIGHBOURS)
                heights[k] = interpolate_height(
                    distances, self._positions.view()[visited_ids[nearest], 2]
                )
                partner_lists.append(visited_ids[self._visited_tree.query_radius(point, radius)])
        nodes = np.arange(first_node, first_node + len(cells), dtype=np.int64)
        self._positions.extend(np.column_stack([points, heights]))
        self._orientations.extend(np.tile(_IDENTITY_XYZW, (len(nodes), 1)))
        self._kinds.extend(np.full(len(nodes), _FRONTIER_NODE, np.int8))
        self._stamps.extend(np.full(len(nodes), -1, np.int64))
        counts = [len(p) for p in partner_lists]
        partners = np.concatenate([none, *partner_lists])
        ends = np.repeat(nodes, counts)
        first = self._append_edges(partners, ends, np.full(len(partners), _FRONTIER, np.int8))
        self._pending.append((partners, ends, np.arange(first, self.num_edges, dtype=np.int64), 0))
        self._frontier_tree.insert_many(points)
        self._frontier_ids.extend(nodes)
        for cell, node in zip(cells, nodes.tolist(), strict=True):
            self._frontier_of_cell[cell] = node
            self._tried_of_cell.setdefault(cell, []).append(node)

    def snapshot(self) -> BuiltMap:
        """The map so far, in canonical order (a copy: later additions do not change it)."""
        self._project_pending()
        sees = self._sees.view()
        topo = TopoMap(
            positions=self._positions.view().copy(),
            orientations=self._orientations.view().copy(),
            node_kinds=self._kinds.view().copy(),
            stamps_ns=self._stamps.view().copy(),
            edges=self._edges.view().copy(),
            edge_kinds=self._edge_kinds.view().copy(),
            edge_states=self._edge_states.view().copy(),
            edge_visibility=_VISIBILITY_OF_FLAGS[2 * sees[:, 0] + sees[:, 1]],
        )
        if len(self._tables) > 1:
            tables = [t for t in self._tables if len(t)]
            merged = (
                VisibilityTable(
                    viewer=np.concatenate([t.viewer for t in tables]),
                    camera=np.concatenate([t.camera for t in tables]),
                    target=np.concatenate([t.target for t in tables]),
                    pixel=np.concatenate([t.pixel for t in tables]).reshape(-1, 2),
                ).sorted()
                if tables
                else VisibilityTable.empty()
            )
            self._tables = [merged]
        return BuiltMap(
            topo=topo, visibility=self._tables[0] if self._tables else VisibilityTable.empty()
        )

    def _project_pending(self) -> None:
        """Project the pairs added since the last call and record what they see."""
        if not self._pending:
            return
        viewers = np.concatenate([p[0] for p in self._pending])
        targets = np.concatenate([p[1] for p in self._pending])
        edges = np.concatenate([p[2] for p in self._pending])
        columns = np.concatenate([np.full(len(p[0]), p[3], np.int64) for p in self._pending])
        self._pending = []
        table, seen = _sightings(
            viewers, targets, self._positions.view(), self._orientations.view(), self.cameras
        )
        self._sees.view()[edges[seen], columns[seen]] = 1
        self._tables.append(table)

    def _append_edges(self, a: IndexArray, b: IndexArray | int, kinds: CodeArray) -> int:
        """Append edges (a[k], b[k]) with a < b, unseen so far; returns the index of the first."""
        pairs = np.empty((len(a), 2), np.int64)
        pairs[:, 0] = a
        pairs[:, 1] = b
        first = self._edges.extend(pairs)
        self._edge_kinds.extend(kinds)
        self._edge_states.extend(_STATE_OF_KIND[kinds])
        self._sees.extend(np.zeros((len(a), 2), np.int64))
        return first
