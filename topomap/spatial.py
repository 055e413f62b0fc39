"""An incremental 2-D k-d tree: insert points one at a time, query neighbours without rebuilds."""

from __future__ import annotations

import logging
import math

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]

DEFAULT_BUFFER_SIZE = 256
"""Points kept in the linear buffer before they are moved into a tree."""

_TIE_TOLERANCE = 1e-9
"""Relative slack on the k-th distance so that points tied with it are all considered."""


class IncrementalKDTree:
    """A set of 2-D points that grows one point (or batch) at a time, with radius and k-NN queries.

    Points get indices 0, 1, 2, ... in insertion order. Storage follows the Bentley–Saxe
    logarithmic method: the newest points sit in a small linear buffer searched by brute force;
    when the buffer is full it is merged with the newest trees of no greater size into one
    ``cKDTree``. Tree sizes strictly decrease from oldest to newest, so there are at most
    ``log2(n / buffer_size) + 1`` trees, each point is rebuilt O(log n) times overall and an
    insert costs O(log n) amortised instead of the O(n log n) of a rebuild. Every tree and the
    buffer hold a contiguous range of indices.

    "Within radius r" means distance <= r, as in ``cKDTree.query_ball_point``.
    """

    def __init__(self, buffer_size: int = DEFAULT_BUFFER_SIZE) -> None:
        """Create an empty tree.

        Args:
            buffer_size: how many of the newest points are searched linearly before they are
                moved into a tree (>= 1).
        """
        if buffer_size < 1:
            raise ValueError(f"buffer_size={buffer_size} must be >= 1")
        self._buffer_size = buffer_size
        self._points: FloatArray = np.zeros((max(buffer_size, 16), 2))  # (capacity, 2)
        self._size = 0
        self._trees: list[tuple[int, int, cKDTree]] = []
        """(start, stop, tree over points[start:stop]), oldest (largest) first."""

    def __len__(self) -> int:
        return self._size

    @property
    def points(self) -> FloatArray:
        """(n, 2) all points inserted so far, in index order (read-only view)."""
        view = self._points[: self._size]
        view.flags.writeable = False
        return view

    @property
    def num_trees(self) -> int:
        """Number of k-d trees currently held (the buffer not counted)."""
        return len(self._trees)

    @property
    def _buffer_start(self) -> int:
        return self._trees[-1][1] if self._trees else 0

    def insert(self, point: FloatArray) -> int:
        """Add one point (2,) and return its index."""
        x, y = (float(v) for v in np.reshape(point, 2))
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"points must be finite, got {[x, y]}")
        index = self._size
        if index == len(self._points):
            grown = np.zeros((2 * len(self._points), 2))
            grown[:index] = self._points
            self._points = grown
        self._points[index, 0] = x
        self._points[index, 1] = y
        self._size = index + 1
        if self._size - self._buffer_start >= self._buffer_size:
            self._flush_buffer()
        return index

    def insert_many(self, points: FloatArray) -> IndexArray:
        """Add points (k, 2) and return their indices (k,)."""
        new = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if not np.all(np.isfinite(new)):
            raise ValueError(f"points must be finite, got {new[~np.isfinite(new).all(axis=1)][:3]}")
        start = self._size
        stop = start + len(new)
        if stop > len(self._points):
            grown = np.zeros((max(stop, 2 * len(self._points)), 2))
            grown[:start] = self._points[:start]
            self._points = grown
        self._points[start:stop] = new
        self._size = stop
        if stop - self._buffer_start >= self._buffer_size:
            self._flush_buffer()
        return np.arange(start, stop, dtype=np.int64)

    def _flush_buffer(self) -> None:
        block_start = self._buffer_start
        block_size = self._size - block_start
        while self._trees and self._trees[-1][1] - self._trees[-1][0] <= block_size:
            block_start = self._trees.pop()[0]
            block_size = self._size - block_start
        # The slice is a view of rows that never change; the tree keeps the array alive even
        # after the point store grows into a new one.
        tree = cKDTree(self._points[block_start : self._size], balanced_tree=False)
        self._trees.append((block_start, self._size, tree))
        logger.debug("k-d tree holds %d points in %d trees", self._size, len(self._trees))

    def query_radius(self, point: FloatArray, radius_m: float) -> IndexArray:
        """Indices (m,), ascending, of the points at distance <= ``radius_m`` of ``point`` (2,)."""
        if self._size == 0:
            return np.zeros(0, dtype=np.int64)
        centre = np.asarray(point, dtype=np.float64).reshape(2)
        found: list[IndexArray] = []
        for start, _, tree in self._trees:
            hits = tree.query_ball_point(centre, radius_m, return_sorted=True)
            if hits:
                found.append(np.asarray(hits, dtype=np.int64) + start)
        buffer_start = self._buffer_start
        if buffer_start < self._size:
            delta = self._points[buffer_start : self._size] - centre
            d2 = delta[:, 0] * delta[:, 0] + delta[:, 1] * delta[:, 1]
            found.append(np.flatnonzero(d2 <= radius_m * radius_m).astype(np.int64) + buffer_start)
        if not found:
            return np.zeros(0, dtype=np.int64)
        return np.concatenate(found)

    def query_nearest(self, point: FloatArray, k: int) -> tuple[IndexArray, FloatArray]:
        """The ``k`` points nearest ``point`` (2,), ties broken by the lower index.

        Returns:
            indices (m,) and distances (m,) in metres, sorted by (distance, index), with
            m = min(k, n).
        """
        centre = np.asarray(point, dtype=np.float64).reshape(2)
        k = min(k, self._size)
        if k <= 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        kth: list[float] = []
        for start, stop, tree in self._trees:
            distances, _ = tree.query(centre, k=min(k, stop - start))
            kth.extend(np.atleast_1d(distances).tolist())
        buffer_start = self._buffer_start
        if buffer_start < self._size:
            delta = self._points[buffer_start : self._size] - centre
            kth.extend(np.hypot(delta[:, 0], delta[:, 1]).tolist())
        radius = float(np.partition(np.asarray(kth), k - 1)[k - 1])
        candidates = self.query_radius(centre, radius * (1.0 + _TIE_TOLERANCE) + _TIE_TOLERANCE)
        return nearest_of(self._points[: self._size], candidates, centre, k)


def nearest_of(
    points: FloatArray, candidates: IndexArray, point: FloatArray, k: int
) -> tuple[IndexArray, FloatArray]:
    """The ``k`` of ``candidates`` (m,) nearest ``point`` (2,), sorted by (distance, index).

    ``points`` (n, 2) holds the coordinates the candidate indices refer to. Distances are
    recomputed here so that every caller ranks the same candidates the same way.

    Returns:
        indices (min(k, m),) and their distances (min(k, m),) in metres.
    """
    delta = points[candidates] - point
    distances = np.hypot(delta[:, 0], delta[:, 1])
    order = np.lexsort((candidates, distances))[:k]
    return candidates[order], distances[order]
