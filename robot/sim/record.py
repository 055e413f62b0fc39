"""Simulated drives written as real ROS recordings (ROS 1 bag, ROS 2 sqlite3 or mcap).

The expert drives the Husky through a site; every control tick writes the command
(geometry_msgs/Twist), the GPS fix (sensor_msgs/NavSatFix), IMU (sensor_msgs/Imu), wheel
odometry (nav_msgs/Odometry) and one JPEG per camera (sensor_msgs/CompressedImage), with the
topic names of the robot config. CameraInfo goes out once a second and /tf_static once at the
start, so ``topomap ingest`` reads a simulated recording exactly as a real one.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from robot.sim.driver import DriverConfig, ExpertDriver
from robot.sim.husky import HuskyConfig, SimHusky, SimObservation
from robot.sim.picture import save_site_picture
from robot.sim.site import Site, SiteConfig, generate_site
from robot.sim.truth import FootprintConfig, compute_truth
from robot.sim.world import build_world
from topomap.codec import encode_jpeg
from topomap.errors import ConfigError
from topomap.geometry.frames import make_transform
from topomap.ingest.messages import StaticTransform
from topomap.ingest.recording import RecordingFormat
from topomap.ingest.sim_sidecar import sim_sidecar_path
from topomap.ingest.writer import RecordingWriter
from topomap.robot_config import RobotConfig

logger = logging.getLogger(__name__)

DEFAULT_START_NS = 1_781_258_400 * 1_000_000_000
"""2026-06-12 10:00 UTC: the simulated recordings' clock starts here."""


@dataclass(frozen=True, slots=True)
class RecordConfig:
    """One simulated drive and how it is written."""

    duration_s: float = 60.0
    format: RecordingFormat = RecordingFormat.ROS2_MCAP
    seed: int = 0
    """Seed of the driver's choices and the sensor noise (the site has its own seed)."""
    gps_noise_m: float = 0.02
    """Horizontal GPS error, 1 sigma (RTK: a few cm; the paper assumes about 1 m)."""
    jpeg_quality: int = 90
    camera_info_hz: float = 1.0
    start_ns: int = DEFAULT_START_NS
    has_images: bool = True
    """False writes no camera topics (a pose-only recording, faster)."""
    action_noise_v_mps: float = 0.0
    """DART-style noise injection: 1 sigma of the noise added to the forward speed the robot
    executes, while cmd_vel keeps the expert's clean command (the label). 0 (the default) drives
    the expert's command unchanged."""
    action_noise_omega_radps: float = 0.0
    """1 sigma of the noise added to the executed yaw rate (see ``action_noise_v_mps``)."""
    action_noise_tau_s: float = 1.0
    """Correlation time of the noise (a first-order autoregressive process at the control
    rate), so that it pushes the robot off the expert's course for a while and the recording
    shows the expert bringing it back."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ConfigError(f"duration_s={self.duration_s!r} must be a positive number")
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"jpeg_quality={self.jpeg_quality!r} must be within 1..100")
        if not (math.isfinite(self.gps_noise_m) and self.gps_noise_m >= 0):
            raise ConfigError(f"gps_noise_m={self.gps_noise_m!r} must be >= 0")
        for name in ("action_noise_v_mps", "action_noise_omega_radps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"{name}={value!r} must be >= 0")
        if not (math.isfinite(self.action_noise_tau_s) and self.action_noise_tau_s > 0):
            raise ConfigError(f"action_noise_tau_s={self.action_noise_tau_s!r} must be positive")

    @property
    def has_action_noise(self) -> bool:
        """True when the executed command differs from the recorded one."""
        return self.action_noise_v_mps > 0 or self.action_noise_omega_radps > 0


class ActionNoise:
    """Correlated (first-order autoregressive) noise on the executed (v, omega) command.

    Each tick ``n <- a n + sqrt(1 - a^2) sigma e`` with ``a = exp(-period / tau)`` and ``e``
    standard normal, so every step's noise has standard deviation ``sigma`` and stays
    correlated for about ``tau`` seconds.
    """

    def __init__(self, config: RecordConfig, control_hz: float, rng: np.random.Generator) -> None:
        self._sigma = np.array([config.action_noise_v_mps, config.action_noise_omega_radps])
        self._decay = math.exp(-1.0 / (control_hz * config.action_noise_tau_s))
        self._rng = rng
        self._state = self._sigma * rng.standard_normal(2)  # (2,) stationary start

    def perturb(self, v_mps: float, omega_radps: float) -> tuple[float, float]:
        """The command to execute for the expert's (v, omega); advances the noise one tick."""
        a = self._decay
        self._state = a * self._state + math.sqrt(1 - a * a) * self._sigma * (
            self._rng.standard_normal(2)
        )
        return v_mps + float(self._state[0]), omega_radps + float(self._state[1])


@dataclass(frozen=True, slots=True)
class RecordSummary:
    """What a simulated drive did and where it went."""

    path: str
    format: str
    site: str
    """Site name for ``topomap ingest --site`` (rebuilds the site for ``sim label``)."""
    site_digest: str
    duration_s: float
    ticks: int
    distance_m: float
    """Horizontal distance the robot truly drove."""
    collisions: int
    unsafe_ticks: int
    """Ticks that ended with the robot's centre on ground the truth marks unsafe."""
    goals_reached: int
    images: int
    wall_s: float
    config: dict[str, object] = field(default_factory=dict)


def _static_transforms(robot: RobotConfig) -> list[StaticTransform]:
    transforms = [
        StaticTransform(robot.base_frame, f"{spec.name}_optical", spec.T_base_camera)
        for spec in robot.cameras
    ]
    transforms.append(
        StaticTransform(robot.base_frame, "gps", make_transform(np.eye(3), robot.gps_antenna_m))
    )
    return transforms


def _write_tick(
    writer: RecordingWriter,
    robot: RobotConfig,
    obs: SimObservation,
    quality: int,
) -> int:
    topics = robot.topics
    stamp = obs.stamp_ns
    if topics.gps is not None:
        g = obs.gps
        writer.write_gps_fix(
            topics.gps, stamp, lat_deg=g.lat_deg, lon_deg=g.lon_deg, alt_m=g.alt_m,
            variance_m2=g.variance_m2,
        )  # fmt: skip
    if topics.imu is not None:
        writer.write_imu(
            topics.imu, stamp, obs.imu_orientation_xyzw,
            angular_velocity_radps=obs.imu_angular_velocity_radps,
            linear_acceleration_mps2=obs.imu_linear_acceleration_mps2,
            frame_id=robot.base_frame,
        )  # fmt: skip
    if topics.odom is not None:
        writer.write_odometry(
            topics.odom, stamp, obs.odom_position_m, obs.odom_orientation_xyzw,
            v_mps=obs.odom_v_mps, omega_radps=obs.odom_omega_radps,
            child_frame_id=robot.base_frame,
        )  # fmt: skip
    for spec in robot.cameras:
        image = obs.images.get(spec.name)
        if image is not None:
            writer.write_compressed_image(
                spec.topic, stamp, encode_jpeg(image, quality), "jpeg",
                frame_id=f"{spec.name}_optical",
            )  # fmt: skip
    return len(obs.images)


def record_drive(
    site: Site,
    robot: RobotConfig,
    out: Path,
    config: RecordConfig | None = None,
    driver: DriverConfig | None = None,
    footprint: FootprintConfig | None = None,
    on_progress: Callable[[int], None] | None = None,
    picture: Path | None = None,
) -> RecordSummary:
    """Drive the expert through ``site`` for ``config.duration_s`` and record it at ``out``.

    With action noise in ``config`` (DART), the robot executes the expert's command plus
    correlated noise while cmd_vel records the expert's clean command.

    ``out`` is a ``.bag`` file (ROS 1) or a bag folder (ROS 2). Next to it go
    ``<out>.sim.json`` (the summary and the resolved config) and ``<out>.truth.npz``: the true
    ``stamps_ns`` (N,), ``positions_m`` (N, 3, site frame) and ``yaw_rad`` (N,) of base_link at
    every tick written.

    Args:
        site: Where to drive.
        robot: Topics, cameras, limits and control rate.
        out: The recording to create (must not exist).
        config: Duration, format, noise, seed.
        driver: How the expert picks routes.
        footprint: The robot the ground truth is computed for.
        on_progress: Called with the number of ticks done, every tick.
        picture: Where to save a top-down PNG of the site with the route driven, if given.

    Raises:
        RecordingError: ``out`` exists already.
        ConfigError: A camera cannot be simulated.
    """
    config = config or RecordConfig()
    began = time.perf_counter()
    truth = compute_truth(site, footprint)
    rng = np.random.default_rng(config.seed)
    world = build_world(site, robot)
    husky_config = HuskyConfig.from_robot(robot, gps_noise_m=config.gps_noise_m)
    expert = ExpertDriver(truth, rng, driver or DriverConfig(control_hz=robot.control_hz))
    ticks = max(1, round(config.duration_s * robot.control_hz))
    info_every = max(1, round(robot.control_hz / config.camera_info_hz))
    cameras = [spec.model() for spec in robot.cameras]
    noise = (
        ActionNoise(config, robot.control_hz, np.random.default_rng([config.seed, 1]))
        if config.has_action_noise
        else None
    )
    distance = 0.0
    collisions = unsafe = images = 0
    stamps: list[int] = []
    poses: list[tuple[float, float, float, float]] = []
    """x, y, z (site frame) and yaw of base_link at each written tick."""
    with (
        SimHusky(
            world, truth, robot, rng, husky_config, start_time_ns=config.start_ns,
            has_cameras=config.has_images,
        ) as husky,
        RecordingWriter(out, config.format) as writer,
    ):  # fmt: skip
        writer.write_tf_static(config.start_ns, _static_transforms(robot))
        images += _write_tick(writer, robot, husky.observe(config.has_images), config.jpeg_quality)
        stamps.append(husky.stamp_ns)
        poses.append((*husky.xy_yaw[:2], float(husky.T_world_robot[2, 3]), husky.xy_yaw[2]))
        report = None
        for tick in range(ticks):
            x, y, yaw = husky.xy_yaw
            v, omega = expert.act(x, y, yaw, report)
            if robot.topics.cmd is not None:
                writer.write_twist(robot.topics.cmd, husky.stamp_ns, v, omega)
            if config.has_images and tick % info_every == 0:
                for spec, model in zip(robot.cameras, cameras, strict=True):
                    if spec.info_topic is not None:
                        writer.write_camera_info(
                            spec.info_topic, husky.stamp_ns, model, frame_id=f"{spec.name}_optical"
                        )
            report = husky.command(*(noise.perturb(v, omega) if noise else (v, omega)))
            stamps.append(husky.stamp_ns)
            poses.append((*husky.xy_yaw[:2], float(husky.T_world_robot[2, 3]), husky.xy_yaw[2]))
            distance += math.hypot(husky.xy_yaw[0] - x, husky.xy_yaw[1] - y)
            collisions += report.is_collision
            unsafe += not report.is_safe
            obs = husky.observe(config.has_images)
            images += _write_tick(writer, robot, obs, config.jpeg_quality)
            if on_progress is not None:
                on_progress(tick + 1)
    wall = time.perf_counter() - began
    summary = RecordSummary(
        path=str(out),
        format=config.format.value,
        site=site.name,
        site_digest=site.digest(),
        duration_s=ticks / robot.control_hz,
        ticks=ticks,
        distance_m=round(distance, 3),
        collisions=collisions,
        unsafe_ticks=unsafe,
        goals_reached=expert.goals_reached,
        images=images,
        wall_s=round(wall, 3),
        config={
            "record": {**asdict(config), "format": config.format.value},
            "driver": asdict(expert.config),
            "footprint": asdict(truth.footprint),
            "husky": asdict(husky_config),
            "robot": robot.name,
        },
    )
    trajectory = np.array(poses)  # (N, 4)
    if picture is not None:
        save_site_picture(site, truth, picture, trajectory[:, :2])
    np.savez_compressed(
        out.parent / f"{out.name}.truth.npz",
        stamps_ns=np.array(stamps, dtype=np.int64),
        positions_m=trajectory[:, :3],
        yaw_rad=trajectory[:, 3],
    )
    sidecar = sim_sidecar_path(out)
    sidecar.write_text(json.dumps(asdict(summary), indent=2) + "\n", encoding="utf-8")
    logger.info(
        "recorded %.0f s (%d ticks, %.1f m, %d collisions) on %s into %s in %.1f s",
        summary.duration_s, ticks, distance, collisions, site.name, out, wall,
    )  # fmt: skip
    return summary


def record_site(
    seed: int,
    robot: RobotConfig,
    out: Path,
    config: RecordConfig | None = None,
    site_config: SiteConfig | None = None,
    on_progress: Callable[[int], None] | None = None,
    picture: Path | None = None,
) -> RecordSummary:
    """Generate site ``seed`` and record a drive through it (see :func:`record_drive`)."""
    site_config = site_config or SiteConfig()
    site = generate_site(seed, site_config)
    return record_drive(site, robot, out, config, on_progress=on_progress, picture=picture)
