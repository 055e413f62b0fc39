"""Typed values decoded from ROS messages: GPS fixes, IMU orientation, odometry, twists, cameras.

The ``parse_*`` functions take a message deserialised by rosbags (ROS 1 and ROS 2 give the
same field names: ``header.stamp.sec``/``nanosec``) and return a frozen value with units in
its field names. Message shapes are described by protocols so that mypy checks every access.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Protocol, cast

import numpy as np
import numpy.typing as npt

from topomap.geometry.camera import Distortion
from topomap.geometry.frames import invert_transform, make_transform, rotation_from_quaternion
from topomap.robot_config import Intrinsics

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

NAVSATFIX = "sensor_msgs/msg/NavSatFix"
IMU = "sensor_msgs/msg/Imu"
ODOMETRY = "nav_msgs/msg/Odometry"
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
IMAGE_TYPES = (IMAGE, COMPRESSED_IMAGE)
TWIST_TYPES = (TWIST, TWIST_STAMPED)

STATUS_NO_FIX = -1
"""sensor_msgs/NavSatStatus: status below 0 means the receiver has no fix."""
COVARIANCE_TYPE_UNKNOWN = 0


class _Time(Protocol):
    sec: int
    nanosec: int


class _Header(Protocol):
    stamp: _Time
    frame_id: str


class _Vector3(Protocol):
    x: float
    y: float
    z: float


class _Quaternion(Protocol):
    x: float
    y: float
    z: float
    w: float


class _NavSatStatus(Protocol):
    status: int


class _NavSatFix(Protocol):
    header: _Header
    status: _NavSatStatus
    latitude: float
    longitude: float
    altitude: float
    position_covariance: npt.NDArray[np.float64]
    position_covariance_type: int


class _Imu(Protocol):
    header: _Header
    orientation: _Quaternion
    orientation_covariance: npt.NDArray[np.float64]
    angular_velocity: _Vector3


class _Pose(Protocol):
    position: _Vector3
    orientation: _Quaternion


class _PoseWithCovariance(Protocol):
    pose: _Pose


class _TwistValue(Protocol):
    linear: _Vector3
    angular: _Vector3


class _TwistWithCovariance(Protocol):
    twist: _TwistValue


class _Odometry(Protocol):
    header: _Header
    child_frame_id: str
    pose: _PoseWithCovariance
    twist: _TwistWithCovariance


class _TwistStamped(Protocol):
    header: _Header
    twist: _TwistValue


class _CameraInfo(Protocol):
    header: _Header
    width: int
    height: int
    distortion_model: str


class _Transform(Protocol):
    translation: _Vector3
    rotation: _Quaternion


class _TransformStamped(Protocol):
    header: _Header
    child_frame_id: str
    transform: _Transform


class _TFMessage(Protocol):
    transforms: Sequence[_TransformStamped]


class _StampedMessage(Protocol):
    header: _Header


def stamp_ns(message: object) -> int:
    """The header stamp of a message with a std_msgs/Header, in ns."""
    stamp = cast(_StampedMessage, message).header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _quaternion(q: _Quaternion) -> FloatArray:
    return np.array([q.x, q.y, q.z, q.w], dtype=np.float64)


def unit_quaternion(x: float, y: float, z: float, w: float) -> tuple[FloatArray, float]:
    """The quaternion (4,) scaled to unit length, and its length (identity when 0)."""
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if norm == 0.0:
        return np.array([0.0, 0.0, 0.0, 1.0]), norm
    return np.array([x / norm, y / norm, z / norm, w / norm]), norm


def _vector(v: _Vector3) -> FloatArray:
    return np.array([v.x, v.y, v.z], dtype=np.float64)


@dataclass(frozen=True, slots=True)
class GpsFix:
    """One sensor_msgs/NavSatFix read from a recording (the robot backends have their own)."""

    stamp_ns: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    status: int
    """NavSatStatus.status: -1 no fix, 0 fix, 1 SBAS, 2 GBAS (RTK)."""
    variance_m2: FloatArray
    """(3,) east, north, up variances from the covariance diagonal (NaN when unknown)."""

    @property
    def has_fix(self) -> bool:
        """Whether the receiver reported a fix with finite coordinates."""
        return self.status > STATUS_NO_FIX and all(
            math.isfinite(v) for v in (self.lat_deg, self.lon_deg, self.alt_m)
        )


def parse_gps_fix(message: object) -> GpsFix:
    """A :class:`GpsFix` from a sensor_msgs/NavSatFix."""
    msg = cast(_NavSatFix, message)
    covariance = np.asarray(msg.position_covariance, dtype=np.float64)
    if msg.position_covariance_type == COVARIANCE_TYPE_UNKNOWN or covariance.shape != (9,):
        variance = np.full(3, np.nan)
    else:
        variance = covariance[[0, 4, 8]].copy()
    return GpsFix(
        stamp_ns=stamp_ns(msg),
        lat_deg=float(msg.latitude),
        lon_deg=float(msg.longitude),
        alt_m=float(msg.altitude),
        status=int(msg.status.status),
        variance_m2=variance,
    )


@dataclass(frozen=True, slots=True)
class ImuOrientation:
    """Orientation and yaw rate from one sensor_msgs/Imu."""

    stamp_ns: int
    orientation_xyzw: FloatArray
    """(4,) rotation of the IMU frame in the world (ENU by REP 145)."""
    angular_velocity_radps: FloatArray
    """(3,) in the IMU frame."""
    has_orientation: bool
    """False when orientation_covariance[0] == -1 (the IMU gives no orientation)."""
    frame_id: str


def parse_imu(message: object) -> ImuOrientation:
    """An :class:`ImuOrientation` from a sensor_msgs/Imu."""
    msg = cast(_Imu, message)
    o = msg.orientation
    q, norm = unit_quaternion(float(o.x), float(o.y), float(o.z), float(o.w))
    has_orientation = bool(msg.orientation_covariance[0] != -1.0) and abs(norm - 1.0) < 0.1
    return ImuOrientation(
        stamp_ns=stamp_ns(msg),
        orientation_xyzw=q,
        angular_velocity_radps=_vector(msg.angular_velocity),
        has_orientation=has_orientation,
        frame_id=msg.header.frame_id,
    )


@dataclass(frozen=True, slots=True)
class Odom:
    """One nav_msgs/Odometry: pose in its frame, twist in the child frame."""

    stamp_ns: int
    position_m: FloatArray
    """(3,) base in ``frame_id``."""
    orientation_xyzw: FloatArray
    """(4,) of T_frame_child."""
    v_mps: float
    """Forward speed (twist.linear.x in the child frame)."""
    omega_radps: float
    """Yaw rate (twist.angular.z)."""
    frame_id: str
    child_frame_id: str


def parse_odometry(message: object) -> Odom:
    """An :class:`Odom` from a nav_msgs/Odometry."""
    msg = cast(_Odometry, message)
    o = msg.pose.pose.orientation
    q, _ = unit_quaternion(float(o.x), float(o.y), float(o.z), float(o.w))
    return Odom(
        stamp_ns=stamp_ns(msg),
        position_m=_vector(msg.pose.pose.position),
        orientation_xyzw=q,
        v_mps=float(msg.twist.twist.linear.x),
        omega_radps=float(msg.twist.twist.angular.z),
        frame_id=msg.header.frame_id,
        child_frame_id=msg.child_frame_id,
    )


@dataclass(frozen=True, slots=True)
class Twist:
    """A velocity command (geometry_msgs/Twist or TwistStamped)."""

    stamp_ns: int
    """Header stamp for TwistStamped; the recording's log time for a bare Twist."""
    v_mps: float
    omega_radps: float


def parse_twist(message: object, msgtype: str, log_time_ns: int) -> Twist:
    """A :class:`Twist` from a TwistStamped, or from a bare Twist stamped ``log_time_ns``."""
    if msgtype == TWIST_STAMPED:
        stamped = cast(_TwistStamped, message)
        return Twist(
            stamp_ns(stamped), float(stamped.twist.linear.x), float(stamped.twist.angular.z)
        )
    twist = cast(_TwistValue, message)
    return Twist(log_time_ns, float(twist.linear.x), float(twist.angular.z))


_DISTORTIONS = {
    "": Distortion.NONE,
    "none": Distortion.NONE,
    "plumb_bob": Distortion.RADTAN,
    "rational_polynomial": Distortion.RADTAN,
    "equidistant": Distortion.EQUIDISTANT,
    "fisheye": Distortion.EQUIDISTANT,
}


@dataclass(frozen=True, slots=True)
class CameraInfo:
    """Intrinsics read from a sensor_msgs/CameraInfo."""

    intrinsics: Intrinsics
    frame_id: str


class CameraInfoError(ValueError):
    """A CameraInfo message cannot be turned into intrinsics (the ingest names the topic)."""


def _first_field(message: object, names: Sequence[str]) -> object:
    for name in names:
        if hasattr(message, name):
            return getattr(message, name)
    return ()


def parse_camera_info(message: object) -> CameraInfo:
    """A :class:`CameraInfo` from a sensor_msgs/CameraInfo.

    Raises:
        CameraInfoError: The distortion model is unknown or K is empty.
    """
    msg = cast(_CameraInfo, message)
    model = msg.distortion_model.strip().lower()
    distortion = _DISTORTIONS.get(model)
    if distortion is None:
        raise CameraInfoError(
            f"distortion_model {msg.distortion_model!r} is not supported; supported: "
            f"{sorted(k for k in _DISTORTIONS if k)}"
        )
    # ROS 2 names the arrays d and k, ROS 1 D and K.
    k = np.asarray(_first_field(msg, ("k", "K")), dtype=np.float64)
    if k.shape != (9,) or k[0] <= 0 or k[4] <= 0:
        raise CameraInfoError(f"K={k.tolist()} is not a camera matrix")
    coeffs = tuple(float(c) for c in np.asarray(_first_field(msg, ("d", "D")), dtype=np.float64))
    if distortion is Distortion.RADTAN:
        coeffs = coeffs[:5] if len(coeffs) >= 5 else (coeffs + (0.0,) * 4)[:4]
        if all(c == 0.0 for c in coeffs):
            distortion, coeffs = Distortion.NONE, ()
    elif distortion is Distortion.EQUIDISTANT:
        coeffs = (coeffs + (0.0,) * 4)[:4]
    else:
        coeffs = ()
    intrinsics = Intrinsics(
        width=int(msg.width),
        height=int(msg.height),
        fx=float(k[0]),
        fy=float(k[4]),
        cx=float(k[2]),
        cy=float(k[5]),
        distortion=distortion,
        coeffs=coeffs,
    )
    return CameraInfo(intrinsics, msg.header.frame_id)


@dataclass(frozen=True, slots=True)
class StaticTransform:
    """One transform of /tf_static: ``T_parent_child`` (4, 4)."""

    parent: str
    child: str
    T_parent_child: FloatArray


def parse_tf_message(message: object) -> list[StaticTransform]:
    """The transforms of a tf2_msgs/TFMessage."""
    msg = cast(_TFMessage, message)
    out = []
    for t in msg.transforms:
        q = _quaternion(t.transform.rotation)
        R = rotation_from_quaternion(q / np.linalg.norm(q))
        out.append(
            StaticTransform(
                parent=t.header.frame_id.lstrip("/"),
                child=t.child_frame_id.lstrip("/"),
                T_parent_child=make_transform(R, _vector(t.transform.translation)),
            )
        )
    return out


def chain_transform(
    transforms: Iterable[StaticTransform], target: str, source: str
) -> FloatArray | None:
    """``T_target_source`` (4, 4) through the tree of ``transforms``, or None if not connected."""
    edges: dict[str, list[tuple[str, FloatArray]]] = {}
    for t in transforms:
        edges.setdefault(t.parent, []).append((t.child, t.T_parent_child))
        edges.setdefault(t.child, []).append((t.parent, invert_transform(t.T_parent_child)))
    target, source = target.lstrip("/"), source.lstrip("/")
    found: dict[str, FloatArray] = {target: np.eye(4)}
    frontier = [target]
    while frontier:
        frame = frontier.pop()
        for neighbour, T_frame_neighbour in edges.get(frame, []):
            if neighbour not in found:
                found[neighbour] = found[frame] @ T_frame_neighbour
                frontier.append(neighbour)
    return found.get(source)
