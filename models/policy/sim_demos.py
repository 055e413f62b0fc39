"""Expert demonstrations recorded in the simulator as real recordings, to train π_θ on.

The expert driver (``robot.sim.driver``) drives random safe routes on a procedural site; every
control tick the simulated Husky's GPS fix, IMU, wheel odometry, the three camera images (JPEG)
and the expert's command are written with :class:`~topomap.ingest.writer.RecordingWriter`, so
the demonstrations go through the same ingest -> store -> export path as a real robot's.
The simulator is imported inside the function.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from models.datasets.bc import EpisodeMark
from topomap.errors import RecordingError
from topomap.ingest.messages import StaticTransform
from topomap.ingest.recording import RecordingFormat
from topomap.ingest.writer import RecordingWriter
from topomap.robot_config import RobotConfig

logger = logging.getLogger(__name__)

START_NS = 1_750_000_000_000_000_000
"""Simulated clock at the start of each demonstration (a plausible wall time)."""


@dataclass(frozen=True, slots=True)
class DemoSummary:
    """What one demonstration recording holds."""

    path: Path
    site_seed: int
    ticks: int
    goals_reached: int
    collisions: int
    marks: tuple[EpisodeMark, ...]


def record_expert_demo(
    path: Path,
    robot: RobotConfig,
    site_seed: int,
    duration_s: float,
    *,
    run_seed: int = 0,
    site_size_m: float = 20.0,
    jpeg_quality: int = 90,
) -> DemoSummary:
    """Drive the expert for ``duration_s`` on the site of ``site_seed`` and record it (ROS 2 mcap).

    ``run_seed`` varies the sensor noise and the expert's routes between recordings of one site.

    Raises:
        RecordingError: ``path`` exists already.
    """
    from robot.sim.driver import DriverConfig, ExpertDriver
    from robot.sim.husky import SimHusky
    from robot.sim.site import SiteConfig, generate_site
    from robot.sim.truth import compute_truth
    from robot.sim.world import build_world

    if path.exists():
        raise RecordingError(path, "exists already")
    site = generate_site(site_seed, SiteConfig(size_x_m=site_size_m, size_y_m=site_size_m))
    truth = compute_truth(site)
    world = build_world(site, robot)
    rng = np.random.default_rng([site_seed, run_seed])
    driver = ExpertDriver(truth, np.random.default_rng([site_seed, run_seed, 1]), DriverConfig())
    ticks = round(duration_s * robot.control_hz)
    marks: list[EpisodeMark] = []
    topics = robot.topics
    with (
        SimHusky(world, truth, robot, rng, start_time_ns=START_NS) as husky,
        RecordingWriter(path, RecordingFormat.ROS2_MCAP) as writer,
    ):
        writer.write_tf_static(START_NS, [
            StaticTransform(robot.base_frame, f"{s.name}_optical", s.T_base_camera)
            for s in robot.cameras
        ])  # fmt: skip
        report = None
        for i in range(ticks):
            obs = husky.observe()
            stamp = obs.stamp_ns
            fix = obs.gps
            writer.write_gps_fix(
                topics.gps or "/gps/fix", stamp, lat_deg=fix.lat_deg, lon_deg=fix.lon_deg,
                alt_m=fix.alt_m, variance_m2=fix.variance_m2,
            )  # fmt: skip
            writer.write_imu(
                topics.imu or "/imu/data", stamp, obs.imu_orientation_xyzw,
                angular_velocity_radps=obs.imu_angular_velocity_radps,
                linear_acceleration_mps2=obs.imu_linear_acceleration_mps2,
            )  # fmt: skip
            writer.write_odometry(
                topics.odom or "/odom", stamp, obs.odom_position_m, obs.odom_orientation_xyzw,
                v_mps=obs.odom_v_mps, omega_radps=obs.odom_omega_radps,
            )  # fmt: skip
            for spec in robot.cameras:
                bgr = cv2.cvtColor(obs.images[spec.name], cv2.COLOR_RGB2BGR)
                ok, jpeg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
                if not ok:
                    raise RecordingError(path, f"JPEG encoding of camera {spec.name!r} failed")
                writer.write_compressed_image(
                    spec.topic, stamp, jpeg.tobytes(), "rgb8; jpeg compressed bgr8",
                    frame_id=f"{spec.name}_optical",
                )  # fmt: skip
                if i == 0 and spec.info_topic is not None:
                    writer.write_camera_info(
                        spec.info_topic, stamp, spec.model(), frame_id=f"{spec.name}_optical"
                    )
            x, y, yaw = husky.xy_yaw
            v, omega = driver.act(x, y, yaw, report)
            writer.write_twist(topics.cmd or "/cmd_vel", stamp, v, omega)
            report = husky.command(v, omega)
            if report.is_collision:
                marks.append(EpisodeMark(str(path), stamp, "collision"))
    logger.info(
        "recorded %s: site %d, %d ticks, %d goals reached, %d collisions",
        path, site_seed, ticks, driver.goals_reached, len(marks),
    )  # fmt: skip
    return DemoSummary(path, site_seed, ticks, driver.goals_reached, len(marks), tuple(marks))
