"""Real recordings for the BC tests: RecordingWriter drives, ingested into a SQLite store."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from models.policy.config import BCConfig
from topomap.geometry.frames import quaternion_from_yaw
from topomap.geometry.geodesy import GeoOrigin, LocalFrame
from topomap.ingest.messages import StaticTransform
from topomap.ingest.pipeline import ingest_recording
from topomap.ingest.recording import RecordingFormat
from topomap.ingest.writer import RecordingWriter
from topomap.robot_config import RobotConfig, load_robot_config
from topomap.store import Store

REPO = Path(__file__).resolve().parents[3]
SIM_ROBOT = REPO / "data" / "robots" / "sim-husky.yaml"
ORIGIN = GeoOrigin(45.5017, -73.5673, 30.0)
START_NS = 1_700_000_000_000_000_000
PERIOD_NS = 200_000_000


def sim_robot() -> RobotConfig:
    return load_robot_config(SIM_ROBOT)


def tiny_config(**overrides: object) -> BCConfig:
    """A policy small enough to train in a test: 56 px images, 16-wide tokens.

    It trains its backbone and sees its motion history (unlike the defaults), so that tests
    exercise every input and every trained weight.
    """
    values: dict[str, object] = {
        "image_size_px": 56, "embed_dim": 16, "reduce_dims": (8, 4), "code_dim": 8,
        "hidden_dim": 64, "hidden_layers": 1, "goal_horizon_steps": 10,
        "freeze_backbone": False, "dropout": 0.0, "has_motion_history": True,
    }  # fmt: skip
    values.update(overrides)
    return BCConfig(**values)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Drive:
    """A drive at 5 Hz with a command profile: turn left, straight, turn right (repeating)."""

    ticks: int = 40
    speed_mps: float = 0.8
    image_px: int = 56
    start_ns: int = START_NS
    start_xy: tuple[float, float] = (0.0, 0.0)
    gap_after_tick: int | None = None
    """Leave out camera frames for 2 s after this tick (the exported episode splits there)."""


def command_at(i: int, drive: Drive) -> tuple[float, float]:
    phase = (i // 10) % 3
    return drive.speed_mps, (0.5, 0.0, -0.5)[phase]


def integrate(drive: Drive) -> list[tuple[float, float, float, float, float]]:
    """(x, y, yaw, v, omega) at every tick, from the commands (held for one period)."""
    x, y = drive.start_xy
    yaw = 0.0
    out = []
    for i in range(drive.ticks):
        v, w = command_at(i, drive)
        out.append((x, y, yaw, v, w))
        dt = PERIOD_NS / 1e9
        mid = yaw + 0.5 * w * dt
        x, y, yaw = x + v * dt * math.cos(mid), y + v * dt * math.sin(mid), yaw + w * dt
    return out


def image_for(camera: str, i: int, size: int) -> np.ndarray:
    base = {"left": (200, 30, 30), "front": (30, 200, 30), "right": (30, 30, 200)}[camera]
    image = np.empty((size, size, 3), np.uint8)
    image[:] = base
    cv2.putText(image, str(i % 100), (2, size // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255))
    return image


def write_drive(path: Path, robot: RobotConfig, drive: Drive = Drive()) -> Path:
    """A ROS 2 mcap bag: GPS, IMU, odometry, cmd_vel and three compressed cameras at 5 Hz."""
    frame = LocalFrame(ORIGIN)
    states = integrate(drive)
    with RecordingWriter(path, RecordingFormat.ROS2_MCAP) as writer:
        writer.write_tf_static(drive.start_ns, [
            StaticTransform(robot.base_frame, f"{s.name}_optical", s.T_base_camera)
            for s in robot.cameras
        ])  # fmt: skip
        for i, (x, y, yaw, v, w) in enumerate(states):
            stamp = drive.start_ns + i * PERIOD_NS
            antenna = np.array([x, y, 0.0]) + robot.gps_antenna_m
            lat, lon, alt = frame.to_wgs84(antenna[None])
            writer.write_gps_fix(robot.topics.gps or "/gps/fix", stamp, lat_deg=float(lat[0]),
                                 lon_deg=float(lon[0]), alt_m=float(alt[0]))  # fmt: skip
            writer.write_imu(robot.topics.imu or "/imu/data", stamp, quaternion_from_yaw(yaw),
                             angular_velocity_radps=(0.0, 0.0, w))  # fmt: skip
            writer.write_odometry(robot.topics.odom or "/odom", stamp, (x, y, 0.0),
                                  quaternion_from_yaw(yaw), v_mps=v, omega_radps=w)  # fmt: skip
            writer.write_twist(robot.topics.cmd or "/cmd_vel", stamp + 1_000_000, v, w)
            in_gap = drive.gap_after_tick is not None and (
                drive.gap_after_tick < i <= drive.gap_after_tick + 10
            )
            for spec in robot.cameras:
                if in_gap:
                    continue
                ok, jpeg = cv2.imencode(
                    ".jpg", cv2.cvtColor(image_for(spec.name, i, drive.image_px), cv2.COLOR_RGB2BGR)
                )
                assert ok
                writer.write_compressed_image(spec.topic, stamp, jpeg.tobytes(),
                                              "rgb8; jpeg compressed bgr8",
                                              frame_id=f"{spec.name}_optical")  # fmt: skip
                if i == 0 and spec.info_topic is not None:
                    writer.write_camera_info(spec.info_topic, stamp, spec.model(),
                                             frame_id=f"{spec.name}_optical")  # fmt: skip
    return path


def ingest_drives(
    store: Store, tmp: Path, robot: RobotConfig, drives: list[Drive], map_name: str = "m"
) -> list[Path]:
    paths = []
    for k, drive in enumerate(drives):
        path = write_drive(tmp / f"{map_name}_{k}_mcap", robot, drive)
        ingest_recording(store, path, robot, site="test", map_name=map_name)
        paths.append(path)
    return paths
