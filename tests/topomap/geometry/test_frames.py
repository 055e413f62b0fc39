from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from topomap.geometry.frames import (
    invert_transform,
    make_transform,
    quaternion_from_rotation,
    quaternion_from_yaw,
    rotation_from_quaternion,
    rotation_from_rpy,
    transform_points,
    wrap_angle,
    yaw_from_quaternion,
)

angles = st.floats(-np.pi, np.pi)
vectors = arrays(np.float64, 3, elements=st.floats(-100, 100))


def _transform(roll: float, pitch: float, yaw: float, t: np.ndarray) -> np.ndarray:
    return make_transform(rotation_from_rpy(roll, pitch, yaw), t)


@settings(max_examples=100, deadline=None)
@given(angles, angles, angles, vectors)
def test_inverse_composes_to_identity(roll: float, pitch: float, yaw: float, t: np.ndarray) -> None:
    T = _transform(roll, pitch, yaw, t)
    np.testing.assert_allclose(T @ invert_transform(T), np.eye(4), atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(angles, angles, angles, vectors, angles, angles, angles, vectors, vectors)
def test_composition_is_associative_on_points(
    r1: float,
    p1: float,
    y1: float,
    t1: np.ndarray,
    r2: float,
    p2: float,
    y2: float,
    t2: np.ndarray,
    point: np.ndarray,
) -> None:
    T_a_b = _transform(r1, p1, y1, t1)
    T_b_c = _transform(r2, p2, y2, t2)
    direct = transform_points(T_a_b @ T_b_c, point[None])
    chained = transform_points(T_a_b, transform_points(T_b_c, point[None]))
    np.testing.assert_allclose(direct, chained, atol=1e-7)


@settings(max_examples=100, deadline=None)
@given(angles, angles, angles)
def test_quaternion_round_trip(roll: float, pitch: float, yaw: float) -> None:
    R = rotation_from_rpy(roll, pitch, yaw)
    np.testing.assert_allclose(rotation_from_quaternion(quaternion_from_rotation(R)), R, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(st.floats(-3.1, 3.1))
def test_yaw_round_trip(yaw: float) -> None:
    np.testing.assert_allclose(yaw_from_quaternion(quaternion_from_yaw(yaw)), yaw, atol=1e-9)


def test_wrap_angle_range() -> None:
    wrapped = wrap_angle(np.array([3 * np.pi, -3 * np.pi / 2, 0.5]))
    np.testing.assert_allclose(wrapped, [-np.pi, np.pi / 2, 0.5])


def test_robot_forward_maps_to_world_by_yaw() -> None:
    T_world_robot = make_transform(rotation_from_rpy(0, 0, np.pi / 2), [1.0, 2.0, 0.0])
    # One metre ahead of a robot facing north (+y) is one metre north of it.
    np.testing.assert_allclose(
        transform_points(T_world_robot, np.array([[1.0, 0, 0]])), [[1.0, 3.0, 0.0]], atol=1e-12
    )
