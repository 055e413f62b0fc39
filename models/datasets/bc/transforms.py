"""Pure transforms of the BC dataset: motion per tick, hindsight goals, episode splits."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from topomap.geometry.frames import invert_transform, transform_from_pose

FloatArray = npt.NDArray[np.float64]
MAX_GAP_PERIODS = 1.5
"""Consecutive ticks further apart than this many periods start a new episode."""


def delta_pose_from_velocity(v_mps: FloatArray, omega_radps: FloatArray, dt_s: float) -> FloatArray:
    """The planar motion over ``dt_s`` at constant (v, omega), as 3 x 4 transforms.

    Args:
        v_mps: (N,) forward speeds.
        omega_radps: (N,) yaw rates.
        dt_s: one control period.

    Returns:
        (N, 3, 4) rows of ``T_robot0_robot1``: the pose after the period in the frame before it.
    """
    v = np.asarray(v_mps, dtype=np.float64)
    w = np.asarray(omega_radps, dtype=np.float64)
    yaw = w * dt_s
    small = np.abs(w) < 1e-9
    safe_w = np.where(small, 1.0, w)
    x = np.where(small, v * dt_s, v / safe_w * np.sin(yaw))
    y = np.where(small, 0.5 * v * w * dt_s**2, v / safe_w * (1.0 - np.cos(yaw)))
    out = np.zeros((len(v), 3, 4))
    c, s = np.cos(yaw), np.sin(yaw)
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1] = c, -s, s, c
    out[:, 2, 2] = 1.0
    out[:, 0, 3], out[:, 1, 3] = x, y
    return out


def hindsight_goal(
    position_t: FloatArray, orientation_t: FloatArray, position_goal: FloatArray
) -> FloatArray:
    """τ(t+k) in the robot frame at t: ``T_robot_world @ p_world``.

    Args:
        position_t: (3,) base_link position at t, world (ENU) metres.
        orientation_t: (4,) quaternion x, y, z, w of ``T_world_robot`` at t.
        position_goal: (3,) or (N, 3) future positions, world metres.

    Returns:
        The same shape as ``position_goal``, in base_link at t (x forward, y left).
    """
    T_robot_world = invert_transform(transform_from_pose(position_t, orientation_t))
    p = np.atleast_2d(position_goal)
    out = p @ T_robot_world[:3, :3].T + T_robot_world[:3, 3]
    return out if np.ndim(position_goal) == 2 else out[0]


def split_episodes(stamps_ns: npt.NDArray[np.int64], period_ns: int) -> npt.NDArray[np.int64]:
    """Episode number of each tick: a new episode starts at every gap over 1.5 periods.

    Args:
        stamps_ns: (N,) increasing tick stamps of one recording.
        period_ns: one control period.

    Returns:
        (N,) episode numbers counting from 0.
    """
    if len(stamps_ns) == 0:
        return np.zeros(0, dtype=np.int64)
    gaps = np.diff(stamps_ns) > MAX_GAP_PERIODS * period_ns
    return np.concatenate([[0], np.cumsum(gaps)]).astype(np.int64)
