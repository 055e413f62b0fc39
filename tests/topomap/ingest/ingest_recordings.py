"""Recordings written for the ingest tests with RecordingWriter, and where the real bags are.

A uniquely named helper module (not conftest.py), so that `from ingest_recordings import ...`
never resolves to another package's conftest when the whole suite runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from topomap.geometry.frames import quaternion_from_yaw
from topomap.geometry.geodesy import GeoOrigin, LocalFrame
from topomap.ingest.messages import StaticTransform
from topomap.ingest.recording import RecordingFormat
from topomap.ingest.writer import RecordingWriter
from topomap.robot_config import RobotConfig

REPO = Path(__file__).resolve().parents[3]
REAL_BAGS = REPO / ".." / "shared" / "data" / "real-bags"
SIM_ROBOT = REPO / "data" / "robots" / "sim-husky.yaml"
ORIGIN = GeoOrigin(45.5017, -73.5673, 30.0)
START_NS = 1_700_000_000_000_000_000

SUFFIX = {
    RecordingFormat.ROS1: "run.bag",
    RecordingFormat.ROS2_SQLITE3: "run_db3",
    RecordingFormat.ROS2_MCAP: "run_mcap",
}


def real_bags() -> Path:
    """The shared real recordings, or skip the test."""
    if not REAL_BAGS.is_dir():
        pytest.skip(f"real recordings not found at {REAL_BAGS.resolve()}")
    return REAL_BAGS


@dataclass(frozen=True)
class Drive:
    """What a synthetic drive contains."""

    duration_s: float = 30.0
    radius_m: float = 4.0
    speed_mps: float = 1.0
    gps_hz: float = 10.0
    imu_hz: float = 50.0
    camera_hz: float = 5.0
    image_size: int = 56
    gps_status: int = 0
    no_fix_every: int = 0
    """Every n-th GPS fix has status -1 (0: none)."""
    header_offset_ns: int = 0
    """Header stamps = log time + this."""
    cameras: tuple[str, ...] = ("left", "front", "right")
    with_imu: bool = True
    with_cmd: bool = True
    image_format: str = "rgb8; jpeg compressed bgr8"
    """CompressedImage format string; the payload is a standard (BGR-order) JPEG."""
    raw_encoding: str | None = None
    """Write raw sensor_msgs/Image in this encoding (rgb8 or bgr8 pixels) instead."""
    start_ns: int = START_NS
    image_log_delay_ns: int = 0
    """Images are logged this long after their stamp (a slow camera pipeline)."""
    with_odom: bool = False
    camera_clock_offset_ns: int = 0
    """Camera header stamps are this far off the other topics' (a camera on its own clock)."""
    left_gap_s: tuple[float, float] | None = None
    """The left camera drops every frame in this time window."""
    odom_yaw_offset_rad: float = 0.0
    """The odometry frame is turned this much from ENU (odom yaw = true yaw - offset)."""
    centre_offset_m: tuple[float, float] = (0.0, 0.0)


def pose_at(t_s: float, drive: Drive) -> tuple[np.ndarray, float]:
    """ENU position (3,) and yaw of a circle driven counter-clockwise from the origin."""
    omega = drive.speed_mps / drive.radius_m
    angle = omega * t_s
    x = drive.centre_offset_m[0] + drive.radius_m * np.sin(angle)
    y = drive.centre_offset_m[1] + drive.radius_m * (1.0 - np.cos(angle))
    return np.array([x, y, 0.0]), angle


def image_for(camera: str, index: int, size: int) -> np.ndarray:
    """An RGB image (size, size, 3) whose colour depends on the camera."""
    colour = {"left": (200, 30, 30), "front": (30, 200, 30), "right": (30, 30, 200)}[camera]
    image = np.empty((size, size, 3), np.uint8)
    image[:] = colour
    cv2.putText(
        image, str(index % 100), (4, size // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255)
    )
    return image


def write_drive(
    path: Path, fmt: RecordingFormat, robot: RobotConfig, drive: Drive = Drive()
) -> Path:
    """Write a drive around a circle: GPS, IMU, cmd_vel, three cameras, CameraInfo, tf_static."""
    frame = LocalFrame(ORIGIN)
    with RecordingWriter(path, fmt) as writer:
        transforms = [
            StaticTransform(robot.base_frame, f"{spec.name}_optical", spec.T_base_camera)
            for spec in robot.cameras
        ]
        writer.write_tf_static(drive.start_ns, transforms)
        events: list[tuple[int, str, int]] = []
        rates = (("gps", drive.gps_hz), ("imu", drive.imu_hz), ("odom", 20.0),
                 ("cam", drive.camera_hz))  # fmt: skip
        for kind, hz in rates:
            if (kind == "imu" and not drive.with_imu) or (kind == "odom" and not drive.with_odom):
                continue
            n = int(drive.duration_s * hz)
            events += [(drive.start_ns + round(i * 1e9 / hz), kind, i) for i in range(n)]
        events.sort()
        for log_ns, kind, i in events:
            t_s = (log_ns - drive.start_ns) / 1e9
            stamp = log_ns + drive.header_offset_ns
            position, yaw = pose_at(t_s, drive)
            if kind == "gps":
                c, s_ = np.cos(yaw), np.sin(yaw)
                lever = robot.gps_antenna_m
                antenna = position + np.array(
                    [c * lever[0] - s_ * lever[1], s_ * lever[0] + c * lever[1], lever[2]]
                )
                lat, lon, alt = frame.to_wgs84(antenna[None])
                status = drive.gps_status
                if drive.no_fix_every and i % drive.no_fix_every == 0:
                    status = -1
                writer.write_gps_fix(
                    robot.topics.gps or "/gps/fix",
                    stamp,
                    lat_deg=float(lat[0]),
                    lon_deg=float(lon[0]),
                    alt_m=float(alt[0]),
                    status=status,
                    log_time_ns=log_ns,
                )
            elif kind == "imu":
                writer.write_imu(
                    robot.topics.imu or "/imu/data",
                    stamp,
                    quaternion_from_yaw(yaw),
                    angular_velocity_radps=(0.0, 0.0, drive.speed_mps / drive.radius_m),
                    log_time_ns=log_ns,
                )
            elif kind == "odom":
                writer.write_odometry(
                    robot.topics.odom or "/odom", stamp, position,
                    quaternion_from_yaw(yaw - drive.odom_yaw_offset_rad),
                    v_mps=drive.speed_mps, omega_radps=drive.speed_mps / drive.radius_m,
                    log_time_ns=log_ns,
                )  # fmt: skip
            else:
                if drive.with_cmd:
                    writer.write_twist(
                        robot.topics.cmd or "/cmd_vel",
                        log_ns,
                        drive.speed_mps,
                        drive.speed_mps / drive.radius_m,
                    )
                for spec in robot.cameras:
                    if spec.name not in drive.cameras:
                        continue
                    gap = drive.left_gap_s
                    if spec.name == "left" and gap is not None and gap[0] <= t_s < gap[1]:
                        continue
                    pixels = image_for(spec.name, i, drive.image_size)
                    image_stamp = stamp + drive.camera_clock_offset_ns
                    if drive.raw_encoding is not None:
                        raw = pixels[..., ::-1] if drive.raw_encoding == "bgr8" else pixels
                        writer.write_image(
                            spec.topic,
                            image_stamp,
                            np.ascontiguousarray(raw),
                            drive.raw_encoding,
                            frame_id=f"{spec.name}_optical",
                            log_time_ns=log_ns + drive.image_log_delay_ns,
                        )
                    else:
                        ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(pixels, cv2.COLOR_RGB2BGR))
                        assert ok
                        writer.write_compressed_image(
                            spec.topic,
                            image_stamp,
                            jpeg.tobytes(),
                            drive.image_format,
                            frame_id=f"{spec.name}_optical",
                            log_time_ns=log_ns + drive.image_log_delay_ns,
                        )
                    if i == 0 and spec.info_topic is not None:
                        writer.write_camera_info(
                            spec.info_topic,
                            stamp,
                            spec.model(),
                            frame_id=f"{spec.name}_optical",
                            log_time_ns=log_ns,
                        )
    return path
