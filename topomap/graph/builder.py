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
    interpolate_height,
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

    Frontier node identity is its cell: a cell gets at most one frontier node ever. When the
    cell becomes occupied its node stays in the map (its edges may carry human labels) and
    merely stops being active.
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
                    builder._frontier_of_cell.setdefault((i, j), node)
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

        A new frontier node sits at its cell's centre, at the height interpolated from the
        nearest visited nodes, and is joined to the visited nodes within r.

        Raises:
            ConfigError: when the builder was made without a :class:`FrontierConfig`.
        """
        if self.frontiers is None:
            raise ConfigError(
                "update_frontiers needs a MapBuilder made with frontiers=FrontierConfig"
            )
        none = np.zeros(0, dtype=np.int64)
        if self._occupancy is None:
            return FrontierUpdate(nodes=none, edges=none, active=none)
        grid = self._occupancy.grid
        cells = self._occupancy.frontier_cells()
        radius = self.config.neighbour_radius_m
        first_node, first_edge = self.num_nodes, self.num_edges
        cell_keys = [(i, j) for i, j in cells.tolist()]
        new_cells = [c for c in cell_keys if c not in self._frontier_of_cell]
        centres = grid.centres_of(np.array(new_cells, dtype=np.int64).reshape(-1, 2))
        visited_ids = self._visited_ids.view()
        if len(new_cells) >= _BULK_FRONTIERS:
            # Many at once (a map continued with a new grid): one throw-away tree is faster.
            visited_positions = self._positions.view()[visited_ids]
            tree = cKDTree(visited_positions[:, :2])
            heights = frontier_heights(centres, visited_positions, tree, HEIGHT_NEIGHBOURS)
            found = tree.query_ball_point(centres, radius, return_sorted=True)
            partner_lists = [visited_ids[np.asarray(p, dtype=np.int64)] for p in found]
        else:
            heights = np.empty(len(new_cells))
            partner_lists = []
            for k, centre in enumerate(centres):
                nearest, distances = self._visited_tree.query_nearest(centre, HEIGHT_NEIGHBOURS)
                heights[k] = interpolate_height(
                    distances, self._positions.view()[visited_ids[nearest], 2]
                )
                partner_lists.append(visited_ids[self._visited_tree.query_radius(centre, radius)])
        nodes = np.arange(first_node, first_node + len(new_cells), dtype=np.int64)
        self._positions.extend(np.column_stack([centres, heights]))
        self._orientations.extend(np.tile(_IDENTITY_XYZW, (len(nodes), 1)))
        self._kinds.extend(np.full(len(nodes), _FRONTIER_NODE, np.int8))
        self._stamps.extend(np.full(len(nodes), -1, np.int64))
        counts = [len(p) for p in partner_lists]
        partners = np.concatenate([none, *partner_lists])
        ends = np.repeat(nodes, counts)
        first = self._append_edges(partners, ends, np.full(len(partners), _FRONTIER, np.int8))
        self._pending.append((partners, ends, np.arange(first, self.num_edges, dtype=np.int64), 0))
        self._frontier_tree.insert_many(centres)
        self._frontier_ids.extend(nodes)
        self._frontier_of_cell.update(zip(new_cells, nodes.tolist(), strict=True))
        active = np.sort(np.array([self._frontier_of_cell[c] for c in cell_keys], dtype=np.int64))
        return FrontierUpdate(
            nodes=np.arange(first_node, self.num_nodes, dtype=np.int64),
            edges=np.arange(first_edge, self.num_edges, dtype=np.int64),
            active=active,
        )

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
