"""Map building: a node every d metres, k-d tree neighbours within r, visibility and frontiers.

Two paths build the same map (paper Sec. III-A, III-D):

* :func:`build_map`, the vectorised batch path over already selected node poses (one
  ``cKDTree`` and ``query_pairs``), for ingesting recordings;
* :class:`MapBuilder`, the incremental path (an :class:`~topomap.spatial.IncrementalKDTree`),
  for the on-robot explorer and for adding a recording to an existing map.

Edge rules: consecutive nodes of one recording are joined by a DRIVEN edge, which is
TRAVERSABLE; two visited nodes within r (horizontal distance <= r) by a NEIGHBOUR edge, and a
frontier node and a visited node within r by a FRONTIER edge, both UNKNOWN until labels or
predictions come from the store. Frontier nodes are never joined to each other. "A sees B" when
B's node position projects into at least one of A's cameras with A's pose as ``T_world_robot``
(:func:`topomap.geometry.camera.project`); frontier nodes have no images, so they see nothing.

Canonical order, which both paths produce: edges sorted by (b, a), i.e. in the order their
later node was added, so a builder only ever appends; visibility rows sorted by
(viewer, camera, target). The frontier nodes of :func:`build_map` follow the visited nodes, one
per frontier cell in (i, j) order, as from a :class:`MapBuilder` that adds every node and then
calls :meth:`MapBuilder.update_frontiers` once.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from topomap.config import FrontierConfig, MapConfig
from topomap.errors import ConfigError, TopomapError
from topomap.frontiers import (
    HEIGHT_NEIGHBOURS,
    FrontierGrid,
    GridExtent,
    OccupancyGrid,
    find_frontiers,
    frontier_heights,
    interpolate_height,
)
from topomap.geometry.camera import CameraModel, project_camera
from topomap.model import EdgeKind, NodeKind, TopoMap, Traversability, Visibility
from topomap.spatial import DEFAULT_BUFFER_SIZE, IncrementalKDTree

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
CodeArray = npt.NDArray[np.int8]
_Scalar = TypeVar("_Scalar", bound=np.generic)

_CHUNK = 1 << 14
"""Directed pairs projected at once: bounds memory, and small enough to stay in cache."""

_BULK_FRONTIERS = 64
"""From this many new frontier nodes on, update_frontiers uses one temporary cKDTree."""

_IDENTITY_XYZW = np.array([0.0, 0.0, 0.0, 1.0])
_IDENTITY_XYZW.flags.writeable = False
_DRIVEN = EdgeKind.DRIVEN.code
_NEIGHBOUR = EdgeKind.NEIGHBOUR.code
_FRONTIER = EdgeKind.FRONTIER.code
_VISITED = NodeKind.VISITED.code
_FRONTIER_NODE = NodeKind.FRONTIER.code
_TRAVERSABLE = Traversability.TRAVERSABLE.code
_UNKNOWN = Traversability.UNKNOWN.code
_VISIBILITY_OF_FLAGS = np.array(
    [Visibility.from_flags(bool(f & 2), bool(f & 1)).code for f in range(4)], dtype=np.int8
)
"""Visibility code indexed by 2 * a_sees_b + b_sees_a."""
_VISIBILITY_OF_FLAGS.flags.writeable = False
# Initial edge state by EdgeKind code: DRIVEN edges are traversable, others unknown.
_STATE_OF_KIND = np.full(len(EdgeKind), _UNKNOWN, dtype=np.int8)
_STATE_OF_KIND[_DRIVEN] = _TRAVERSABLE
_STATE_OF_KIND.flags.writeable = False


class MapInputError(TopomapError):
    """Poses given to map building are malformed; the message names the field and the value."""


@dataclass(frozen=True, slots=True)
class VisibilityTable:
    """Where each end of an edge appears in the images of the other: one row per sighting.

    Row k says that node ``target[k]`` projects to ``pixel[k]`` in camera ``camera[k]`` of node
    ``viewer[k]``; viewer and target are joined by an edge. Pairs with no row are not visible.
    """

    viewer: IndexArray
    """(K,) node whose image it is (always a visited node)."""
    camera: IndexArray
    """(K,) index into the camera list the map was built with."""
    target: IndexArray
    """(K,) node seen in that image."""
    pixel: FloatArray
    """(K, 2) (u, v) pixel of the target, OpenCV convention."""

    def __post_init__(self) -> None:
        k = len(self.viewer)
        for name, want in (("camera", (k,)), ("target", (k,)), ("pixel", (k, 2))):
            got = np.shape(getattr(self, name))
            if got != want:
                raise ValueError(f"VisibilityTable.{name} has shape {got}, expected {want}")
        for name, dtype in (
            ("viewer", np.int64), ("camera", np.int64), ("target", np.int64),
            ("pixel", np.float64),
        ):  # fmt: skip
            column = np.ascontiguousarray(getattr(self, name), dtype=dtype)
            column.flags.writeable = False
            object.__setattr__(self, name, column)

    @classmethod
    def empty(cls) -> VisibilityTable:
        """A table without rows."""
        none = np.zeros(0, np.int64)
        return cls(viewer=none, camera=none, target=none, pixel=np.zeros((0, 2)))

    def __len__(self) -> int:
        return len(self.viewer)

    def sorted(self) -> VisibilityTable:
        """The same rows in canonical (viewer, camera, target) order."""
        if len(self) == 0:
            return self
        span_node = int(max(self.viewer.max(), self.target.max())) + 1
        span_camera = int(self.camera.max()) + 1
        # One int64 key, (viewer, camera, target) in mixed radix: one argsort beats lexsort.
        key = (self.viewer * span_camera + self.camera) * span_node + self.target
        order = np.argsort(key, kind="stable")
        return VisibilityTable(
            viewer=self.viewer[order],
            camera=self.camera[order],
            target=self.target[order],
            pixel=self.pixel[order],
        )


@dataclass(frozen=True, slots=True)
class BuiltMap:
    """A map and the visibility rows behind its edges' visibility codes."""

    topo: TopoMap
    visibility: VisibilityTable


@dataclass(frozen=True, slots=True)
class NodeUpdate:
    """What :meth:`MapBuilder.add_node` added."""

    node: int
    """Index of the new visited node."""
    edges: IndexArray
    """(m,) indices of the new edges, all ending at ``node``."""


@dataclass(frozen=True, slots=True)
class FrontierUpdate:
    """What :meth:`MapBuilder.update_frontiers` added, and the frontier set now."""

    nodes: IndexArray
    """(f,) indices of the new frontier nodes."""
    edges: IndexArray
    """(e,) indices of the new FRONTIER edges."""
    active: IndexArray
    """(a,) ascending indices of all frontier nodes whose cell is a frontier now."""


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
        centres = grid.centres_of(cells)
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


def _sightings(
    viewers: IndexArray,
    targets: IndexArray,
    positions: FloatArray,
    orientations: FloatArray,
    cameras: Sequence[CameraModel],
) -> tuple[VisibilityTable, BoolArray]:
    """Which targets (M,) each viewer (M,) sees: canonical rows, and (M,) seen by any camera.

    ``positions`` (N, 3) and ``orientations`` (N, 4) are indexed by the node indices. Work is
    done in chunks to bound memory.
    """
    seen = np.zeros(len(viewers), dtype=bool)
    parts: list[tuple[IndexArray, IndexArray, IndexArray, FloatArray]] = []
    for start in range(0, len(viewers) if cameras else 0, _CHUNK):
        v = viewers[start : start + _CHUNK]
        t = targets[start : start + _CHUNK]
        projected = _project_quaternion_pairs(positions[v], orientations[v], positions[t], cameras)
        for c, (pixels, visible) in enumerate(projected):
            seen[start : start + len(v)] |= visible
            count = int(visible.sum())
            parts.append((v[visible], np.full(count, c, np.int64), t[visible], pixels[visible]))
    if not parts:
        return VisibilityTable.empty(), seen
    table = VisibilityTable(
        viewer=np.concatenate([p[0] for p in parts]),
        camera=np.concatenate([p[1] for p in parts]),
        target=np.concatenate([p[2] for p in parts]),
        pixel=np.concatenate([p[3] for p in parts]).reshape(-1, 2),
    )
    return table.sorted(), seen


def project_pairs(
    viewer_positions_m: FloatArray,
    R_world_viewer: FloatArray,
    target_positions_m: FloatArray,
    cameras: Sequence[CameraModel],
) -> list[tuple[FloatArray, BoolArray]]:
    """Project each target into each camera of its viewer, vectorised over pairs.

    Equivalent to :func:`topomap.geometry.camera.project` of ``target_positions_m[k]`` with
    ``T_world_robot`` the viewer's pose, for every pair k at once.

    Args:
        viewer_positions_m: (M, 3) viewer positions, map frame.
        R_world_viewer: (M, 3, 3) viewer rotations (of ``T_world_robot``).
        target_positions_m: (M, 3) target positions, map frame.
        cameras: the viewers' cameras.

    Returns:
        One (pixels (M, 2), visible (M,)) per camera.
    """
    d = target_positions_m - viewer_positions_m  # (M, 3) in the world frame
    R = R_world_viewer
    # p_robot = R^T d, written out: element-wise arithmetic is the same for every batch size.
    p_robot = [R[:, 0, k] * d[:, 0] + R[:, 1, k] * d[:, 1] + R[:, 2, k] * d[:, 2] for k in range(3)]
    return _project_robot_points(p_robot, cameras)


def _project_quaternion_pairs(
    viewer_positions_m: FloatArray,
    viewer_orientations_xyzw: FloatArray,
    target_positions_m: FloatArray,
    cameras: Sequence[CameraModel],
) -> list[tuple[FloatArray, BoolArray]]:
    """:func:`project_pairs` with viewer orientations (M, 4) as quaternions x, y, z, w.

    The rotation's entries are formed column by column from the normalised quaternion, which
    is much faster than gathering (M, 3, 3) matrices.
    """
    q = viewer_orientations_xyzw / np.linalg.norm(viewer_orientations_xyzw, axis=1)[:, None]
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    d = target_positions_m - viewer_positions_m  # (M, 3) in the world frame
    dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, xw, yw, zw = x * y, x * z, y * z, x * w, y * w, z * w
    # p_robot = R^T d, with R the rotation matrix of q: p_robot[k] = sum_j R[j, k] d[j].
    p_robot = [
        (1.0 - 2.0 * (yy + zz)) * dx + 2.0 * (xy + zw) * dy + 2.0 * (xz - yw) * dz,
        2.0 * (xy - zw) * dx + (1.0 - 2.0 * (xx + zz)) * dy + 2.0 * (yz + xw) * dz,
        2.0 * (xz + yw) * dx + 2.0 * (yz - xw) * dy + (1.0 - 2.0 * (xx + yy)) * dz,
    ]
    return _project_robot_points(p_robot, cameras)


def _project_robot_points(
    p_robot: list[FloatArray], cameras: Sequence[CameraModel]
) -> list[tuple[FloatArray, BoolArray]]:
    """Project points given as x, y, z columns (M,) in base_link into each camera."""
    out: list[tuple[FloatArray, BoolArray]] = []
    p_camera = np.empty((len(p_robot[0]), 3))
    for camera in cameras:
        # p_camera = R_base_camera^T (p_robot - t_base_camera), written out.
        R_bc, t_bc = camera.T_base_camera[:3, :3], camera.T_base_camera[:3, 3]
        q = [p_robot[j] - t_bc[j] for j in range(3)]
        for k in range(3):
            p_camera[:, k] = q[0] * R_bc[0, k] + q[1] * R_bc[1, k] + q[2] * R_bc[2, k]
        out.append(project_camera(camera, p_camera))
    return out


def _check_positions(positions_m: FloatArray, field: str) -> FloatArray:
    positions = np.asarray(positions_m, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise MapInputError(f"{field} has shape {positions.shape}, expected (N, 3)")
    bad = np.flatnonzero(~np.isfinite(positions).all(axis=1))
    if len(bad):
        raise MapInputError(
            f"{field}[{bad[0]}]={positions[bad[0]].tolist()} is not finite "
            f"({len(bad)} of {len(positions)} rows)"
        )
    return positions


def _check_poses(
    positions_m: FloatArray,
    orientations_xyzw: FloatArray,
    stamps_ns: npt.NDArray[np.int64],
    segments: npt.NDArray[np.int64] | None,
) -> tuple[FloatArray, FloatArray, npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Validated positions (N, 3), orientations (N, 4), stamps (N,) and segment ids (N,)."""
    positions = _check_positions(positions_m, "positions_m")
    n = len(positions)
    orientations = np.asarray(orientations_xyzw, dtype=np.float64)
    stamps = np.asarray(stamps_ns)
    segment_ids = np.zeros(n, np.int64) if segments is None else np.asarray(segments)
    for field, array, want in (
        ("orientations_xyzw", orientations, (n, 4)), ("stamps_ns", stamps, (n,)),
        ("segments", segment_ids, (n,)),
    ):  # fmt: skip
        if array.shape != want:
            raise MapInputError(f"{field} has shape {array.shape}, expected {want}")
    for field, array in (("stamps_ns", stamps), ("segments", segment_ids)):
        if n and not np.issubdtype(array.dtype, np.integer):
            raise MapInputError(f"{field} must hold integers, got dtype {array.dtype}")
    norms = np.linalg.norm(orientations, axis=1)
    bad = np.flatnonzero(~(np.abs(norms - 1.0) < 1e-3))
    if len(bad):
        raise MapInputError(
            f"orientations_xyzw[{bad[0]}]={orientations[bad[0]].tolist()} is not a unit "
            f"quaternion (norm {norms[bad[0]]:.6g}; {len(bad)} of {n} rows)"
        )
    return positions, orientations, stamps.astype(np.int64), segment_ids.astype(np.int64)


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


def _check_pose(
    position_m: FloatArray, orientation_xyzw: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """One validated pose: position (3,) and orientation (4,)."""
    position = np.asarray(position_m, dtype=np.float64).reshape(-1)
    orientation = np.asarray(orientation_xyzw, dtype=np.float64).reshape(-1)
    if position.shape != (3,) or not all(math.isfinite(v) for v in position.tolist()):
        raise MapInputError(f"position_m={position.tolist()} must be 3 finite numbers")
    norm = math.sqrt(sum(v * v for v in orientation.tolist())) if orientation.shape == (4,) else 0.0
    if not abs(norm - 1.0) < 1e-3:
        raise MapInputError(
            f"orientation_xyzw={orientation.tolist()} must be a unit quaternion (norm {norm:.6g})"
        )
    return position, orientation
