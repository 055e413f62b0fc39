"""Fast parsing of fixed-layout sensor messages straight from their ROS 1 or CDR bytes.

Pose and command topics arrive at 50-200 Hz, and rosbags' generic deserialiser costs about
25 µs per sensor_msgs/Imu, more than everything else the ingest does with it. The parsers here
read the fields with ``struct`` in a few µs. Each one checks that it consumed exactly the
message (up to CDR's final padding); when it did not, or the CDR data is big-endian, it
returns None and the caller falls back to rosbags, so an unexpected layout costs speed, never
correctness. Only the standard ROS types are parsed this way: NavSatFix, Imu, Odometry, Twist
and TwistStamped.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from topomap.ingest import messages as m

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_F64 = {n: struct.Struct(f"<{n}d") for n in (1, 3, 4, 6, 7, 9)}


class _Reader:
    """A little-endian cursor; for CDR, primitives are aligned relative to byte 4."""

    __slots__ = ("data", "is_cdr", "pos")

    def __init__(self, data: bytes | memoryview, is_cdr: bool) -> None:
        self.data = data
        self.is_cdr = is_cdr
        self.pos = 4 if is_cdr else 0

    def align(self, size: int) -> None:
        if self.is_cdr:
            self.pos += (-(self.pos - 4)) % size

    def header(self) -> tuple[int, str]:
        """std_msgs/Header: (stamp_ns, frame_id); ROS 1 has a uint32 seq first."""
        if not self.is_cdr:
            self.pos += 4
        sec, nanosec = _STAMP.unpack_from(self.data, self.pos)
        self.pos += 8
        return sec * 1_000_000_000 + nanosec, self.string()

    def string(self) -> str:
        self.align(4)
        (size,) = _U32.unpack_from(self.data, self.pos)
        self.pos += 4
        raw = bytes(self.data[self.pos : self.pos + size])
        self.pos += size
        if self.is_cdr:
            raw = raw.rstrip(b"\0")
        return raw.decode("utf-8", errors="replace")

    def f64(self, count: int) -> tuple[float, ...]:
        self.align(8)
        values = _F64[count].unpack_from(self.data, self.pos)
        self.pos += 8 * count
        return values

    def skip_f64(self, count: int) -> None:
        self.align(8)
        self.pos += 8 * count
        if self.pos > len(self.data):
            raise struct.error(f"message ends before byte {self.pos}")

    def int8_uint16(self) -> tuple[int, int]:
        (status,) = struct.unpack_from("<b", self.data, self.pos)
        self.pos += 1
        self.align(2)
        (service,) = struct.unpack_from("<H", self.data, self.pos)
        self.pos += 2
        return status, service

    def u8(self) -> int:
        (value,) = struct.unpack_from("<B", self.data, self.pos)
        self.pos += 1
        return int(value)

    def is_done(self) -> bool:
        """Whether the whole message was read (CDR may end with up to 7 padding bytes)."""
        rest = len(self.data) - self.pos
        return rest == 0 or (self.is_cdr and 0 <= rest < 8)


def _gps_fix(r: _Reader) -> m.GpsFix:
    stamp_ns, _ = r.header()
    status, _ = r.int8_uint16()
    lat, lon, alt = r.f64(3)
    covariance = r.f64(9)
    covariance_type = r.u8()
    variance = (
        np.full(3, np.nan)
        if covariance_type == m.COVARIANCE_TYPE_UNKNOWN
        else np.array([covariance[0], covariance[4], covariance[8]])
    )
    return m.GpsFix(stamp_ns, lat, lon, alt, status, variance)


def _imu(r: _Reader) -> m.ImuOrientation:
    stamp_ns, frame_id = r.header()
    q, norm = m.unit_quaternion(*r.f64(4))
    orientation_covariance_0 = r.f64(1)[0]
    r.pos += 64
    angular = np.array(r.f64(3))
    r.skip_f64(9 + 3 + 9)
    return m.ImuOrientation(
        stamp_ns=stamp_ns,
        orientation_xyzw=q,
        angular_velocity_radps=angular,
        has_orientation=orientation_covariance_0 != -1.0 and abs(norm - 1.0) < 0.1,
        frame_id=frame_id,
    )


def _odometry(r: _Reader) -> m.Odom:
    stamp_ns, frame_id = r.header()
    child = r.string()
    pose = r.f64(7)
    r.skip_f64(36)
    twist = r.f64(6)
    r.skip_f64(36)
    q, _ = m.unit_quaternion(*pose[3:])
    return m.Odom(
        stamp_ns=stamp_ns,
        position_m=np.array(pose[:3]),
        orientation_xyzw=q,
        v_mps=twist[0],
        omega_radps=twist[5],
        frame_id=frame_id,
        child_frame_id=child,
    )


def _twist_stamped(r: _Reader) -> m.Twist:
    stamp_ns, _ = r.header()
    twist = r.f64(6)
    return m.Twist(stamp_ns, twist[0], twist[5])


_PARSERS: dict[str, Callable[[_Reader], object]] = {
    m.NAVSATFIX: _gps_fix,
    m.IMU: _imu,
    m.ODOMETRY: _odometry,
    m.TWIST_STAMPED: _twist_stamped,
}

FAST_TYPES = frozenset((*_PARSERS, m.TWIST))
"""Message types :func:`parse_fast` handles."""


def parse_fast(
    data: bytes | memoryview, msgtype: str, is_cdr: bool, log_time_ns: int
) -> object | None:
    """The typed value (:mod:`topomap.ingest.messages`) of a serialised message, or None.

    Args:
        data: The message bytes (CDR including its 4-byte encapsulation header).
        msgtype: ROS 2 style type name.
        is_cdr: True for ROS 2 (CDR), False for ROS 1.
        log_time_ns: The recording's time, which stamps a bare geometry_msgs/Twist.

    Returns:
        A GpsFix, ImuOrientation, Odom or Twist; None when the type is not one of
        :data:`FAST_TYPES`, the CDR data is big-endian, or the bytes do not fit the layout.
    """
    if is_cdr and (len(data) < 4 or data[1] != 1):
        return None
    reader = _Reader(data, is_cdr)
    try:
        if msgtype == m.TWIST:
            twist = reader.f64(6)
            value: object = m.Twist(log_time_ns, twist[0], twist[5])
        else:
            parser = _PARSERS.get(msgtype)
            if parser is None:
                return None
            value = parser(reader)
    except (struct.error, UnicodeDecodeError):
        return None
    return value if reader.is_done() else None
