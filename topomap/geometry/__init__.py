"""Geometry: rigid frames, WGS84 <-> local ENU, and camera projection."""

from __future__ import annotations

from topomap.geometry.camera import CameraModel, Distortion, project, project_camera
from topomap.geometry.frames import (
    invert_transform,
    make_transform,
    quaternion_from_rotation,
    rotation_from_quaternion,
    rotation_from_rpy,
    transform_from_pose,
    transform_points,
    yaw_from_quaternion,
)
from topomap.geometry.geodesy import GeoOrigin, LocalFrame

__all__ = [
    "CameraModel",
    "Distortion",
    "GeoOrigin",
    "LocalFrame",
    "invert_transform",
    "make_transform",
    "project",
    "project_camera",
    "quaternion_from_rotation",
    "rotation_from_quaternion",
    "rotation_from_rpy",
    "transform_from_pose",
    "transform_points",
    "yaw_from_quaternion",
]
