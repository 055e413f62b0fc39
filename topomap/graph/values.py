"""Values of map building (built maps, visibility rows, updates), codes and input checks."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import numpy.typing as npt

from topomap.errors import MapInputError
from topomap.model import EdgeKind, NodeKind, TopoMap, Traversability, Visibility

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
