"""The compiled loops (numba) of :mod:`topomap.planning.selection`: path times and an open tour.

:data:`path_times_kernel` is one Dijkstra from the start node over the CSR arrays of an
:class:`~topomap.planning.astar.Adjacency` (a binary heap with lazy deletion, as the A* loop in
:mod:`topomap.planning.astar_kernel`) that also keeps each node's first hop, so a target's
turn-then-drive time is known the moment it is settled. It stops when every target is settled;
asked for the least time only, as soon as the settled distance alone takes longer than the best
target found: every target still open would take at least that.

An open tour starts at the robot, visits every cluster once and does not come back. It is built
greedily (the cheapest next cluster each time) and then improved by 2-opt (reverse the stretch
of the tour that shortens it most) until no reversal helps. Costs are times: ``first_s[k]`` from
the robot to cluster ``k``, ``between_s[k, l]`` (symmetric) from cluster ``k`` to cluster ``l``;
a reversal keeps the stretch's inner legs, so they must be symmetric, while the robot's leg
never is reversed.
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

PathTimesKernel = Callable[
    [IndexArray, IndexArray, FloatArray, FloatArray, int, BoolArray, FloatArray, float, float,
     float, bool],
    FloatArray,
]  # fmt: skip
"""(indptr, indices, weights_m, positions_m, start, is_target (N,), xy_m (2,), yaw_rad,
max_speed_mps, max_turn_radps, is_least_only) -> (N,) turn-then-drive time of every target
settled (inf elsewhere, and for targets not settled before the early stop)."""

TourKernel = Callable[[FloatArray, FloatArray], IndexArray]
"""(first_s (n,), between_s (n, n)) -> the visiting order (n,) of the clusters."""


def _sift_down(heap_d: FloatArray, heap_node: IndexArray, size: int) -> None:
    """Restore the min-heap order of slots 0..size-1 after the root was replaced."""
    i = 0
    while True:
        left, best = 2 * i + 1, i
        if left < size and heap_d[left] < heap_d[best]:
            best = left
        if left + 1 < size and heap_d[left + 1] < heap_d[best]:
            best = left + 1
        if best == i:
            return
        heap_d[i], heap_d[best] = heap_d[best], heap_d[i]
        heap_node[i], heap_node[best] = heap_node[best], heap_node[i]
        i = best


_compiled_sift_down: Callable[[FloatArray, IndexArray, int], None] = njit(cache=True, nogil=True)(
    _sift_down
)


def _turn_rad(positions_m: FloatArray, node: int, xy_m: FloatArray, yaw_rad: float) -> float:
    """|heading change| in [0, π] to face ``node`` from ``xy_m``; 0 when standing on it."""
    dx = positions_m[node, 0] - xy_m[0]
    dy = positions_m[node, 1] - xy_m[1]
    if dx == 0.0 and dy == 0.0:
        return 0.0
    error = (math.atan2(dy, dx) - yaw_rad + math.pi) % (2.0 * math.pi) - math.pi
    return abs(error)


_compiled_turn_rad: Callable[[FloatArray, int, FloatArray, float], float] = njit(
    cache=True, nogil=True
)(_turn_rad)


def _path_times(
    indptr: IndexArray,
    indices: IndexArray,
    weights_m: FloatArray,
    positions_m: FloatArray,
    start: int,
    is_target: BoolArray,
    xy_m: FloatArray,
    yaw_rad: float,
    max_speed_mps: float,
    max_turn_radps: float,
    is_least_only: bool,
) -> FloatArray:
    """Dijkstra from ``start`` with first hops; see :data:`PathTimesKernel`."""
    n = indptr.shape[0] - 1
    times = np.full(n, np.inf)
    distance = np.full(n, np.inf)
    first_hop = np.full(n, -1, dtype=np.int64)
    is_closed = np.zeros(n, dtype=np.bool_)
    capacity = indices.shape[0] + 1
    heap_d = np.empty(capacity)
    heap_node = np.empty(capacity, dtype=np.int64)
    distance[start] = 0.0
    first_hop[start] = start
    heap_d[0], heap_node[0] = 0.0, start
    size = 1
    best_s = np.inf
    open_targets = int(is_target.sum())
    while size > 0 and open_targets > 0:
        d, u = heap_d[0], heap_node[0]
        size -= 1
        if size > 0:
            heap_d[0], heap_node[0] = heap_d[size], heap_node[size]
            _compiled_sift_down(heap_d, heap_node, size)
        if is_closed[u]:
            continue
        if is_least_only and d / max_speed_mps > best_s:
            break  # every open target takes longer than the best one
        is_closed[u] = True
        if is_target[u]:
            hop = first_hop[u]
            turn = 0.0 if hop == start else _compiled_turn_rad(positions_m, hop, xy_m, yaw_rad)
            times[u] = turn / max_turn_radps + d / max_speed_mps
            best_s = min(best_s, times[u])
            open_targets -= 1
        for k in range(indptr[u], indptr[u + 1]):
            v = indices[k]
            new_d = d + weights_m[k]
            if is_closed[v] or new_d >= distance[v]:
                continue
            distance[v] = new_d
            first_hop[v] = v if u == start else first_hop[u]
            i = size  # push and sift up
            heap_d[i], heap_node[i] = new_d, v
            size += 1
            while i > 0:
                up = (i - 1) // 2
                if heap_d[up] <= heap_d[i]:
                    break
                heap_d[i], heap_d[up] = heap_d[up], heap_d[i]
                heap_node[i], heap_node[up] = heap_node[up], heap_node[i]
                i = up
    return times


path_times_kernel: PathTimesKernel = njit(cache=True, nogil=True)(_path_times)
"""The compiled :func:`_path_times`."""

_GAIN_S = 1e-9
"""A reversal must save more than this (s) to count: no loops on rounding."""


def _greedy(first_s: FloatArray, between_s: FloatArray) -> IndexArray:
    """The cheapest next cluster each time, from the robot; ties -> lowest index."""
    n = first_s.shape[0]
    order = np.empty(n, dtype=np.int64)
    is_done = np.zeros(n, dtype=np.bool_)
    here = -1
    for step in range(n):
        best, best_cost = -1, np.inf
        for k in range(n):
            if is_done[k]:
                continue
            cost = first_s[k] if here < 0 else between_s[here, k]
            if best < 0 or cost < best_cost:
                best, best_cost = k, cost
        order[step] = best
        is_done[best] = True
        here = best
    return order


_compiled_greedy: TourKernel = njit(cache=True, nogil=True)(_greedy)


def _leg_s(first_s: FloatArray, between_s: FloatArray, order: IndexArray, i: int, k: int) -> float:
    """Cost of the leg into cluster ``k`` from the tour stop before position ``i`` (robot at 0)."""
    if i == 0:
        return float(first_s[k])
    return float(between_s[order[i - 1], k])


_compiled_leg_s: Callable[[FloatArray, FloatArray, IndexArray, int, int], float] = njit(
    cache=True, nogil=True
)(_leg_s)


def _open_tour(first_s: FloatArray, between_s: FloatArray) -> IndexArray:
    """Greedy then best-improvement 2-opt; see :data:`TourKernel`."""
    order = _compiled_greedy(first_s, between_s)
    n = order.shape[0]
    for _ in range(16 * n * n + 1):  # every move saves time; the cap only guards rounding
        best_gain, best_i, best_j = _GAIN_S, -1, -1
        for i in range(n - 1):
            into_i = _compiled_leg_s(first_s, between_s, order, i, order[i])
            for j in range(i + 1, n):
                out_j = 0.0 if j == n - 1 else between_s[order[j], order[j + 1]]
                into_j = _compiled_leg_s(first_s, between_s, order, i, order[j])
                out_i = 0.0 if j == n - 1 else between_s[order[i], order[j + 1]]
                gain = into_i + out_j - into_j - out_i
                if gain > best_gain:
                    best_gain, best_i, best_j = gain, i, j
        if best_i < 0:
            break
        order[best_i : best_j + 1] = order[best_i : best_j + 1][::-1].copy()
    return order


open_tour_kernel: TourKernel = njit(cache=True, nogil=True)(_open_tour)
"""The compiled :func:`_open_tour`; the first call in a process compiles or loads the cache."""
