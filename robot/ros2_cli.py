"""``topomap sim ros2``: the simulated Husky served as a ROS 2 robot, in real time.

Registered in the ``topomap.commands`` entry-point group as ``sim.ros2``. MuJoCo, rclpy and
the simulator are imported inside the function, so ``topomap --help`` stays fast.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path

from topomap.resources import SIM_ROBOT

logger = logging.getLogger(__name__)

"""The simulated Husky's robot config shipped with topomap."""


def sim_ros2(
    site: int,
    minutes: float = 60.0,
    size: str = "20x20",
    robot: Path = SIM_ROBOT,
    seed: int = 0,
    domain_id: int | None = None,
    jpeg_quality: int = 90,
    obstacle_scale: float = 1.0,
) -> None:
    """Serve procedural forest site SITE as a ROS 2 robot until --minutes pass (or Ctrl-C).

    Publishes the simulated Husky over ROS 2 on the robot config's topics, in real time at its
    control rate: the three cameras (JPEG CompressedImage, Image on a topic not ending in
    /compressed), NavSatFix, Imu, Odometry, CameraInfo, the supervisor's interventions on
    /topomap/intervention (std_msgs/String) and /tf_static where tf2_msgs is installed; it
    drives with the geometry_msgs/Twist it hears on cmd_vel and stops when none has come for
    0.5 s. The robot starts at the site's centre facing east. rcl reads ROS_DOMAIN_ID (unless
    --domain-id is given), ROS_AUTOMATIC_DISCOVERY_RANGE (LOCALHOST: this machine only) and
    RMW_IMPLEMENTATION.

    Examples:
        topomap sim ros2 --site 7
        topomap sim ros2 --site 7 --size 30x30 --minutes 10 --domain-id 5
        topomap explore --ros2 --robot data/robots/sim-husky.yaml --trav runs/A --bc runs/B
            --db runs/ros2.sqlite --out runs/ros2-7    (in another shell; one line)

    Args:
        site: Seed of the site; the same seed and size give the same site.
        minutes: Wall-clock minutes to serve.
        size: Site size in metres, east x north, e.g. 20x20.
        robot: Robot config with the topics, cameras and limits.
        seed: Seed of the sensor noise.
        domain_id: ROS domain (default: ROS_DOMAIN_ID, else 0).
        jpeg_quality: JPEG quality of the camera images, 1..100.
        obstacle_scale: Multiplies the density of trees, logs and rocks.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")  # MuJoCo picks its GL backend on first import
    from robot.backends.ros2_sim import serve_sim_over_ros2
    from robot.backends.sim import SimBackend
    from robot.sim.site import SiteConfig, generate_site, parse_size
    from topomap.errors import ConfigError
    from topomap.robot_config import load_robot_config

    if minutes <= 0:
        raise ConfigError(f"--minutes {minutes!r} must be positive")
    size_x, size_y = parse_size(size)
    sim_site = generate_site(
        site, SiteConfig(size_x_m=size_x, size_y_m=size_y, obstacle_scale=obstacle_scale)
    )
    robot_config = load_robot_config(robot)
    started = time.monotonic()
    with SimBackend(sim_site, robot_config, seed) as backend:
        cameras = ", ".join(c.topic for c in robot_config.cameras)
        print(  # noqa: T201 (CLI output)
            f"serving site {sim_site.name} over ROS 2 for {minutes:g} min: cameras {cameras}, "
            f"GPS {robot_config.topics.gps}, commands on {robot_config.topics.cmd}",
            flush=True,
        )
        ticks = serve_sim_over_ros2(
            backend, 60.0 * minutes, domain_id=domain_id, jpeg_quality=jpeg_quality
        )
        print(  # noqa: T201 (CLI output)
            f"served {ticks} ticks in {time.monotonic() - started:.0f} s: "
            f"{backend.odometer_m:.1f} m driven, {len(backend.interventions)} interventions"
        )
