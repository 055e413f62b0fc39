"""The compiled open-tour loop (numba) behind :func:`topomap.planning.selection.open_tour`.

An open tour starts at the robot, visits every cluster once and does not come back. It is built
greedily (the cheapest next cluster each time) and then improved by 2-opt (reverse the stretch
of the tour that shortens it most) until no reversal helps. Costs are times: ``first_s[k]`` from
the robot to cluster ``k``, ``between_s[k, l]`` (symmetric) from cluster ``k`` to cluster ``l``;
a reversal keeps the stretch's inner legs, so they must be symmetric, while the robot's leg
never is reversed.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt
from numba import njit

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]

TourKernel = Callable[[FloatArray, FloatArray], IndexArray]
"""(first_s (n,), between_s (n, n)) -> the visiting order (n,) of the clusters."""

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
