"""Frontier-selection costs: the paper's turn-then-drive time, and straight-line distance.

The rankings on the planning graph (``PATH_TIME``, ``TOUR``) are in
:mod:`topomap.planning.selection`.
"""

from __future__ import annotations

from enum import Enum

import numpy as np
import numpy.typing as npt

from topomap.geometry.frames import wrap_angle

FloatArray = npt.NDArray[np.float64]


class Selection(Enum):
    """How the explorer ranks frontiers (paper Sec. III-D; the others for comparison)."""

    KINEMATIC = "kinematic"
    """Least time to turn toward the frontier at the max turn rate, then drive to it (the paper)."""
    EUCLIDEAN = "euclidean"
    """Least straight-line distance."""
    PATH_TIME = "path-time"
    """Least time to turn toward the path's first hop, then drive the planning graph's shortest
    path (:func:`topomap.planning.selection.path_times_s`)."""
    TOUR = "tour"
    """The first frontier cluster of an open tour through all of them (greedy, then 2-opt), to
    its candidate of least path time (:func:`topomap.planning.selection.tour_choice`)."""

    @property
    def needs_graph(self) -> bool:
        """Whether the ranking needs the planning graph (not just the straight line)."""
        return self in (Selection.PATH_TIME, Selection.TOUR)


def bearing_errors_rad(xy_m: FloatArray, yaw_rad: float, targets_xy_m: FloatArray) -> FloatArray:
    """Signed heading changes (n,) in [-π, π) to face each target (positive: turn left).

    Args:
        xy_m: robot position, map-frame metres (only x, y are used).
        yaw_rad: robot heading, counter-clockwise from east.
        targets_xy_m: (n, 2+) target positions; only x, y are used.
    """
    delta = np.atleast_2d(np.asarray(targets_xy_m, dtype=np.float64))[:, :2] - np.asarray(xy_m)[:2]
    bearing = np.arctan2(delta[:, 1], delta[:, 0])
    errors: FloatArray = wrap_angle(bearing - yaw_rad)
    return errors


def turn_angles_rad(xy_m: FloatArray, yaw_rad: float, targets_xy_m: FloatArray) -> FloatArray:
    """Absolute heading changes (n,) in [0, π] to face each target from ``xy_m`` (2,)."""
    turns: FloatArray = np.abs(bearing_errors_rad(xy_m, yaw_rad, targets_xy_m))
    return turns


def euclidean_distances_m(xy_m: FloatArray, targets_xy_m: FloatArray) -> FloatArray:
    """Horizontal distances (n,) from ``xy_m`` (2,) to ``targets_xy_m`` (n, 2+)."""
    delta = np.atleast_2d(np.asarray(targets_xy_m, dtype=np.float64))[:, :2] - np.asarray(xy_m)[:2]
    distances: FloatArray = np.hypot(delta[:, 0], delta[:, 1])
    return distances


def kinematic_times_s(
    xy_m: FloatArray,
    yaw_rad: float,
    targets_xy_m: FloatArray,
    max_speed_mps: float,
    max_turn_radps: float,
) -> FloatArray:
    """Turn-then-drive times (n,): turn in place toward each target, then drive straight to it.

    ``t = |wrap(bearing - yaw)| / max_turn_radps + distance / max_speed_mps``.

    Args:
        xy_m: robot position (2,), map-frame metres.
        yaw_rad: robot heading.
        targets_xy_m: (n, 2+) targets.
        max_speed_mps: the robot's top linear speed, > 0.
        max_turn_radps: the robot's top turn rate, > 0.
    """
    if not (max_speed_mps > 0 and max_turn_radps > 0):
        raise ValueError(
            f"max_speed_mps={max_speed_mps} and max_turn_radps={max_turn_radps} must be > 0"
        )
    turns = turn_angles_rad(xy_m, yaw_rad, targets_xy_m)
    times: FloatArray = turns / max_turn_radps + euclidean_distances_m(xy_m, targets_xy_m) / (
        max_speed_mps
    )
    return times


def selection_costs(
    selection: Selection,
    xy_m: FloatArray,
    yaw_rad: float,
    targets_xy_m: FloatArray,
    max_speed_mps: float,
    max_turn_radps: float,
) -> FloatArray:
    """Costs (n,) of ``targets_xy_m`` (n, 2+) under ``selection``; lower is preferred.

    Raises:
        ValueError: a ranking that needs the planning graph (:attr:`Selection.needs_graph`).
    """
    if selection is Selection.KINEMATIC:
        return kinematic_times_s(xy_m, yaw_rad, targets_xy_m, max_speed_mps, max_turn_radps)
    if selection is Selection.EUCLIDEAN:
        return euclidean_distances_m(xy_m, targets_xy_m)
    raise ValueError(
        f"selection {selection.value!r} ranks on the planning graph: use "
        "topomap.planning.explore.select_frontier with a SelectionGraph; straight-line costs "
        f"are {Selection.KINEMATIC.value!r} and {Selection.EUCLIDEAN.value!r}"
    )
