"""The compiled A* search loop (numba) behind :func:`topomap.planning.astar.plan_path`.

The loop works on the CSR arrays of an :class:`~topomap.planning.astar.Adjacency` only: a
binary min-heap of (f, g, node) held in three preallocated arrays, with lazy deletion (a node
popped a second time is skipped), so one query allocates O(N + 2M) memory once and does no
Python work per node. The heuristic is computed lazily, per node reached: the straight-line
3-D distance to the goal, raised to the ALT landmark bound when landmark distances are given.

The pure-Python :func:`topomap.planning.astar.plan_path_reference` runs the same search with
``heapq`` and is what the tests compare this loop against.

:data:`csr_rows` builds those CSR arrays from an edge list in one counting-sort pass, and
:data:`reached_from` walks them for the nodes connected to one.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt
from numba import njit

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

SearchKernel = Callable[
    [IndexArray, IndexArray, FloatArray, FloatArray, FloatArray, int, int],
    tuple[float, IndexArray],
]
"""(indptr, indices, weights_m, positions_m, landmark_distances_m, start, goal) ->
(path length m, CSR entries of the path start -> goal); length -1 when unreachable."""


def _heuristic_m(
    positions_m: FloatArray, landmark_distances_m: FloatArray, node: int, goal: int
) -> float:
    """Lower bound on the graph distance ``node`` -> ``goal``; inf when it cannot be reached."""
    dx = positions_m[node, 0] - positions_m[goal, 0]
    dy = positions_m[node, 1] - positions_m[goal, 1]
    dz = positions_m[node, 2] - positions_m[goal, 2]
    bound = math.sqrt(dx * dx + dy * dy + dz * dz)
    for landmark in range(landmark_distances_m.shape[0]):
        to_goal = landmark_distances_m[landmark, goal]
        to_node = landmark_distances_m[landmark, node]
        if math.isinf(to_goal) and math.isinf(to_node):
            continue  # neither reaches this landmark: it says nothing
        gap = abs(to_goal - to_node)  # inf when exactly one of them reaches it: unreachable
        bound = max(bound, gap)
    return bound


_compiled_heuristic_m: Callable[[FloatArray, FloatArray, int, int], float] = njit(
    cache=True, nogil=True
)(_heuristic_m)


def _is_before(
    heap_f: FloatArray, heap_g: FloatArray, heap_node: IndexArray, first: int, second: int
) -> bool:
    """Heap order of two slots: lower f, then lower g, then lower node (as ``heapq`` tuples)."""
    if heap_f[first] != heap_f[second]:
        return bool(heap_f[first] < heap_f[second])
    if heap_g[first] != heap_g[second]:
        return bool(heap_g[first] < heap_g[second])
    return bool(heap_node[first] < heap_node[second])


_compiled_is_before: Callable[[FloatArray, FloatArray, IndexArray, int, int], bool] = njit(
    cache=True, nogil=True
)(_is_before)


def _swap(heap_f: FloatArray, heap_g: FloatArray, heap_node: IndexArray, i: int, j: int) -> None:
    heap_f[i], heap_f[j] = heap_f[j], heap_f[i]
    heap_g[i], heap_g[j] = heap_g[j], heap_g[i]
    heap_node[i], heap_node[j] = heap_node[j], heap_node[i]


_compiled_swap: Callable[[FloatArray, FloatArray, IndexArray, int, int], None] = njit(
    cache=True, nogil=True
)(_swap)


def _node_of_entry(indptr: IndexArray, entry: int) -> int:
    """The node whose CSR row holds ``entry``: the source of that directed edge (binary search)."""
    return int(np.searchsorted(indptr, entry, side="right")) - 1


node_of_entry: Callable[[IndexArray, int], int] = njit(cache=True, nogil=True)(_node_of_entry)


def _search(
    indptr: IndexArray,
    indices: IndexArray,
    weights_m: FloatArray,
    positions_m: FloatArray,
    landmark_distances_m: FloatArray,
    start: int,
    goal: int,
) -> tuple[float, IndexArray]:
    """A* from ``start`` to ``goal``; see :data:`SearchKernel`."""
    n = indptr.shape[0] - 1
    no_path = np.zeros(0, dtype=np.int64)
    if start == goal:
        return 0.0, no_path
    g = np.full(n, np.inf)
    h = np.full(n, -1.0)  # -1: not computed yet
    parent = np.full(n, -1, dtype=np.int64)  # the CSR entry the best path arrives over
    is_closed = np.zeros(n, dtype=np.bool_)
    capacity = indices.shape[0] + 1  # one push per successful relaxation, plus the start
    heap_f = np.empty(capacity)
    heap_g = np.empty(capacity)
    heap_node = np.empty(capacity, dtype=np.int64)
    h[start] = _compiled_heuristic_m(positions_m, landmark_distances_m, start, goal)
    if math.isinf(h[start]):
        return -1.0, no_path
    g[start] = 0.0
    heap_f[0], heap_g[0], heap_node[0] = h[start], 0.0, start
    size = 1
    while size > 0:
        cost, u = heap_g[0], heap_node[0]
        size -= 1
        if size > 0:  # move the last slot to the root and sift it down
            heap_f[0], heap_g[0], heap_node[0] = heap_f[size], heap_g[size], heap_node[size]
            i = 0
            while True:
                left, best = 2 * i + 1, i
                if left < size and _compiled_is_before(heap_f, heap_g, heap_node, left, best):
                    best = left
                if left + 1 < size and _compiled_is_before(
                    heap_f, heap_g, heap_node, left + 1, best
                ):
                    best = left + 1
                if best == i:
                    break
                _compiled_swap(heap_f, heap_g, heap_node, i, best)
                i = best
        if is_closed[u]:
            continue
        if u == goal:
            hops = 0
            node = goal
            while parent[node] >= 0:
                hops += 1
                node = node_of_entry(indptr, parent[node])
            entries = np.empty(hops, dtype=np.int64)
            node = goal
            for k in range(hops - 1, -1, -1):
                entries[k] = parent[node]
                node = node_of_entry(indptr, parent[node])
            return cost, entries
        is_closed[u] = True
        for k in range(indptr[u], indptr[u + 1]):
            v = indices[k]
            new_cost = cost + weights_m[k]
            if is_closed[v] or new_cost >= g[v]:
                continue
            if h[v] < 0.0:
                h[v] = _compiled_heuristic_m(positions_m, landmark_distances_m, v, goal)
            if math.isinf(h[v]):
                continue  # the goal cannot be reached from v
            g[v] = new_cost
            parent[v] = k
            i = size  # push and sift up
            heap_f[i], heap_g[i], heap_node[i] = new_cost + h[v], new_cost, v
            size += 1
            while i > 0:
                up = (i - 1) // 2
                if not _compiled_is_before(heap_f, heap_g, heap_node, i, up):
                    break
                _compiled_swap(heap_f, heap_g, heap_node, i, up)
                i = up
    return -1.0, no_path


search: SearchKernel = njit(cache=True, nogil=True)(_search)
"""The compiled :func:`_search`; the first call in a process compiles or loads the cache."""


CsrKernel = Callable[
    [FloatArray, IndexArray, IndexArray],
    tuple[IndexArray, IndexArray, FloatArray, IndexArray],
]
"""(positions_m, edges, edge_ids) -> (indptr, indices, weights_m, edge_ids) of the CSR."""


def _csr_rows(
    positions_m: FloatArray, edges: IndexArray, edge_ids: IndexArray
) -> tuple[IndexArray, IndexArray, FloatArray, IndexArray]:
    """Both directions of the edges ``edges[edge_ids]`` in CSR rows, by counting sort.

    With a = ``edges[edge_ids, 0]`` and b = ``edges[edge_ids, 1]`` (m,), row ``u`` holds, in
    this order, the entries u -> b[k] for every k with a[k] == u, then u -> a[k] for every k
    with b[k] == u, each in k order: what a stable argsort of the sources ``[a, b]`` gives, in
    O(N + m) instead of O(m log m). The weight of an entry is the 3-D distance between its
    ends, summed as ``np.linalg.norm`` does (no fused multiply-add: numba's default).
    """
    num_nodes = len(positions_m)
    m = len(edge_ids)
    indptr = np.zeros(num_nodes + 1, dtype=np.int64)
    lengths = np.empty(m, dtype=np.float64)
    for k in range(m):
        a = edges[edge_ids[k], 0]
        b = edges[edge_ids[k], 1]
        indptr[a + 1] += 1
        indptr[b + 1] += 1
        dx = positions_m[a, 0] - positions_m[b, 0]
        dy = positions_m[a, 1] - positions_m[b, 1]
        dz = positions_m[a, 2] - positions_m[b, 2]
        lengths[k] = math.sqrt(dx * dx + dy * dy + dz * dz)
    for u in range(num_nodes):
        indptr[u + 1] += indptr[u]
    fill = indptr[:-1].copy()
    indices = np.empty(2 * m, dtype=np.int64)
    weights = np.empty(2 * m, dtype=np.float64)
    ids = np.empty(2 * m, dtype=np.int64)
    for half in range(2):
        for k in range(m):
            u = edges[edge_ids[k], half]
            slot = fill[u]
            fill[u] = slot + 1
            indices[slot] = edges[edge_ids[k], 1 - half]
            weights[slot] = lengths[k]
            ids[slot] = edge_ids[k]
    return indptr, indices, weights, ids


csr_rows: CsrKernel = njit(cache=True, nogil=True)(_csr_rows)


def _reached_from(indptr: IndexArray, indices: IndexArray, start: int) -> BoolArray:
    """(N,) True for the nodes connected to ``start`` over the CSR rows (a breadth-first walk)."""
    n = len(indptr) - 1
    reached = np.zeros(n, dtype=np.bool_)
    queue = np.empty(n, dtype=np.int64)
    reached[start] = True
    queue[0] = start
    head, tail = 0, 1
    while head < tail:
        u = queue[head]
        head += 1
        for k in range(indptr[u], indptr[u + 1]):
            v = indices[k]
            if not reached[v]:
                reached[v] = True
                queue[tail] = v
                tail += 1
    return reached


reached_from: Callable[[IndexArray, IndexArray, int], BoolArray] = njit(cache=True, nogil=True)(
    _reached_from
)
