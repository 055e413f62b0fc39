"""Rigid transforms in SE(3) as 4x4 matrices, with one naming convention.

``T_a_b`` maps points expressed in frame ``b`` into frame ``a``:
``p_a = T_a_b @ p_b``. So ``T_world_robot`` is the robot's pose in the world, and
``T_world_robot @ T_robot_camera == T_world_camera``. Quaternions are ``(x, y, z, w)``
as in ROS messages. Robot bodies use x forward, y left, z up (REP 103); camera frames are
optical frames: z forward, x right, y down.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

FloatArray = npt.NDArray[np.float64]

R_BODY_OPTICAL: FloatArray = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""(3, 3) rotation of an optical frame (z forward, x right, y down) in a body frame
(x forward, y left, z up) looking the same way."""


def make_transform(rotation: FloatArray, translation: FloatArray) -> FloatArray:
    """The 4x4 transform with ``rotation`` (3, 3) and ``translation`` (3,)."""
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = translation
    return T


def invert_transform(T_a_b: FloatArray) -> FloatArray:
    """``T_b_a`` from ``T_a_b`` (4, 4), using the rotation's transpose."""
    R = T_a_b[:3, :3]
    T = np.eye(4)
    T[:3, :3] = R.T
    T[:3, 3] = -R.T @ T_a_b[:3, 3]
    return T


def transform_points(T_a_b: FloatArray, points_b: FloatArray) -> FloatArray:
    """Points (N, 3) in frame b expressed in frame a, (N, 3)."""
    points = np.asarray(points_b, dtype=np.float64)
    return points @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def rotation_from_quaternion(quaternion_xyzw: FloatArray) -> FloatArray:
    """Rotation matrix (3, 3) or (N, 3, 3) of unit quaternions (4,) or (N, 4), x y z w."""
    matrix: FloatArray = Rotation.from_quat(quaternion_xyzw).as_matrix()
    return matrix


def quaternion_from_rotation(rotation: FloatArray) -> FloatArray:
    """Unit quaternion (4,) or (N, 4), x y z w with w >= 0, of rotation (3, 3) or (N, 3, 3)."""
    quaternion: FloatArray = Rotation.from_matrix(rotation).as_quat(canonical=True)
    return quaternion


def rotation_from_rpy(roll_rad: float, pitch_rad: float, yaw_rad: float) -> FloatArray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), the ROS convention; positive pitch tilts x down."""
    matrix: FloatArray = Rotation.from_euler("ZYX", [yaw_rad, pitch_rad, roll_rad]).as_matrix()
    return matrix


def quaternion_from_yaw(yaw_rad: float | FloatArray) -> FloatArray:
    """Quaternion(s) (4,) or (N, 4) of a rotation by ``yaw_rad`` about z."""
    half = np.asarray(yaw_rad, dtype=np.float64) / 2.0
    zeros = np.zeros_like(half)
    return np.stack([zeros, zeros, np.sin(half), np.cos(half)], axis=-1)


def yaw_from_quaternion(quaternion_xyzw: FloatArray) -> FloatArray:
    """Heading (rad, counter-clockwise from x/east) of quaternion(s) (4,) or (N, 4)."""
    q = np.asarray(quaternion_xyzw, dtype=np.float64)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    yaw: FloatArray = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return yaw


def transform_from_pose(position: FloatArray, quaternion_xyzw: FloatArray) -> FloatArray:
    """``T_world_body`` (4, 4) of a position (3,) and orientation quaternion (4,)."""
    return make_transform(rotation_from_quaternion(quaternion_xyzw), position)


def wrap_angle(angle_rad: float | FloatArray) -> FloatArray:
    """Angle(s) wrapped into [-pi, pi)."""
    wrapped: FloatArray = (np.asarray(angle_rad) + np.pi) % (2.0 * np.pi) - np.pi
    return wrapped
