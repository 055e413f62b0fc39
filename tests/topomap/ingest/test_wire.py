"""topomap.ingest.wire: the fast CDR/ROS 1 path against rosbags' deserialisation."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from topomap.ingest import messages as m
from topomap.ingest.recording import RawMessage, Recording
from topomap.ingest.wire import parse_fast


def values_equal(a: object, b: object) -> bool:
    for name in a.__dataclass_fields__:  # type: ignore[attr-defined]
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, np.ndarray):
            if not np.array_equal(x, y, equal_nan=True):
                return False
        elif x != y:
            return False
    return True


def test_fast_path_equals_rosbags_deserialisation(recording_path: Path) -> None:
    slow: dict[str, Callable[[object, RawMessage], object]] = {
        m.NAVSATFIX: lambda msg, raw: m.parse_gps_fix(msg),
        m.IMU: lambda msg, raw: m.parse_imu(msg),
        m.ODOMETRY: lambda msg, raw: m.parse_odometry(msg),
        m.TWIST: lambda msg, raw: m.parse_twist(msg, raw.msgtype, raw.log_time_ns),
        m.TWIST_STAMPED: lambda msg, raw: m.parse_twist(msg, raw.msgtype, raw.log_time_ns),
    }
    checked = 0
    with Recording.open(recording_path) as recording:
        for raw in recording.iter_raw(
            ["/gps/fix", "/imu/data", "/odom", "/cmd_vel", "/cmd_stamped"]
        ):
            fast = parse_fast(raw.data, raw.msgtype, recording.is_ros2, raw.log_time_ns)
            reference = slow[raw.msgtype](recording.deserialize(raw), raw)
            assert fast is not None, raw.msgtype
            assert values_equal(fast, reference), (raw.msgtype, fast, reference)
            checked += 1
            # A message cut short is refused, not misread.
            assert parse_fast(raw.data[:-8], raw.msgtype, recording.is_ros2, 0) is None
    assert checked == 100


def test_big_endian_cdr_falls_back() -> None:
    data = bytes([0, 0, 0, 0]) + bytes(48)
    assert parse_fast(data, m.TWIST, True, 0) is None
