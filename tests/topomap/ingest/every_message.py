"""A recording of every message type RecordingWriter builds, in each format and sink."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from topomap.geometry.camera import CameraModel, Distortion
from topomap.geometry.frames import make_transform, quaternion_from_yaw, rotation_from_rpy
from topomap.ingest.mcap_file import McapFileSink
from topomap.ingest.messages import StaticTransform
from topomap.ingest.recording import RecordingFormat
from topomap.ingest.writer import RecordingWriter

T0 = 1_600_000_000_123_456_789
CAMERA = CameraModel(
    "front",
    640,
    480,
    500.0,
    501.0,
    319.5,
    239.5,
    Distortion.RADTAN,
    (0.1, -0.05, 0.001, 0.002, 0.01),
)
T_BASE_MOUNT = make_transform(rotation_from_rpy(0.0, 0.2, 0.3), np.array([0.3, 0.0, 0.5]))
T_MOUNT_OPTICAL = make_transform(rotation_from_rpy(-np.pi / 2, 0.0, -np.pi / 2), np.zeros(3))
FORMATS = [
    (RecordingFormat.ROS1, "run.bag"),
    (RecordingFormat.ROS2_SQLITE3, "run_db3"),
    (RecordingFormat.ROS2_MCAP, "run_mcap"),
]


def write_everything(path: Path, fmt: RecordingFormat, **kwargs: str) -> Path:
    with RecordingWriter(path, fmt, **kwargs) as writer:
        fill(writer)
    return path


def fill(w: RecordingWriter) -> None:
    """Every message type the writer builds: one tf_static and CameraInfo, 20 of the others."""
    w.write_tf_static(
        T0,
        [
            StaticTransform("base_link", "mount", T_BASE_MOUNT),
            StaticTransform("mount", "front_optical", T_MOUNT_OPTICAL),
        ],
    )
    w.write_camera_info("/front/camera_info", T0, CAMERA, frame_id="front_optical")
    for i in range(20):
        t = T0 + i * 50_000_000
        w.write_gps_fix(
            "/gps/fix",
            t,
            lat_deg=45.5 + i * 1e-6,
            lon_deg=-73.6,
            alt_m=30.0 + i,
            status=i % 3 - 1,
            variance_m2=None if i % 2 else (0.1, 0.2, 0.3),
            log_time_ns=t + 7,
        )
        w.write_imu(
            "/imu/data",
            t,
            quaternion_from_yaw(0.1 * i),
            angular_velocity_radps=(0.01, 0.02, 0.1 * i),
            frame_id="imu_link",
        )
        w.write_odometry(
            "/odom",
            t,
            (i, 2.0 * i, 0.5),
            quaternion_from_yaw(-0.2 * i),
            v_mps=0.3 * i,
            omega_radps=-0.1 * i,
            child_frame_id="base_footprint",
        )
        w.write_twist("/cmd_vel", t, 0.5, -0.25 * i)
        w.write_twist("/cmd_stamped", t, -0.5, 0.25 * i, is_stamped=True)
        w.write_compressed_image("/front/compressed", t, bytes([i]) * 10, "jpeg")
        w.write_image("/front/raw", t, np.full((2, 3, 3), i, np.uint8), "rgb8")


def write_mcap_file(
    path: Path, flush_every_s: float = 1.0, chunk_size_bytes: int = 1 << 20
) -> McapFileSink:
    sink = McapFileSink(path, flush_every_s=flush_every_s, chunk_size_bytes=chunk_size_bytes)
    with RecordingWriter(sink) as writer:
        fill(writer)
    return sink
