"""What the explorer reads from the sensors: the robot's pose, and whether they are fresh.

A GPS fix or camera image older than :attr:`SafetyConfig.stale_s` stops the robot
(:func:`stale_reason`); stale for :attr:`SafetyConfig.give_up_s` ends the run. The pose is the
GPS antenna's position less its lever arm, rotated by the IMU orientation
(:func:`pose_from_observation`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from robot.backends.base import Observation
from topomap.errors import ConfigError
from topomap.geometry.frames import make_transform, rotation_from_quaternion
from topomap.geometry.geodesy import LocalFrame

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class SafetyConfig:
    """When the robot must stop."""

    stale_s: float = 1.0
    """A GPS fix or camera image older than this stops the robot."""
    give_up_s: float = 10.0
    """Stale sensors for this long end the run."""

    def __post_init__(self) -> None:
        if not (0 < self.stale_s < self.give_up_s):
            raise ConfigError(
                f"SafetyConfig.stale_s={self.stale_s} must be > 0 and below "
                f"give_up_s={self.give_up_s}"
            )


def pose_from_observation(
    observation: Observation, frame: LocalFrame, antenna_m: FloatArray
) -> FloatArray | None:
    """``T_world_robot`` (4, 4) in ``frame`` from GPS and IMU; None before both have arrived.

    The antenna sits at ``antenna_m`` (3,) in base_link, so base_link is the antenna position
    minus the rotated offset.
    """
    if observation.gps is None or observation.imu_orientation_xyzw is None:
        return None
    gps = observation.gps
    antenna = frame.to_enu(gps.lat_deg, gps.lon_deg, gps.alt_m).reshape(3)
    R = rotation_from_quaternion(observation.imu_orientation_xyzw)
    return make_transform(R, antenna - R @ antenna_m)


def stale_reason(observation: Observation, safety: SafetyConfig) -> str | None:
    """Why the sensors are too old to drive on, or None when they are fresh."""
    limit_ns = safety.stale_s * 1e9
    now = observation.stamp_ns
    if observation.gps is None:
        return "no GPS fix yet"
    if now - observation.gps.stamp_ns > limit_ns:
        return f"GPS fix older than {safety.stale_s:g} s"
    for name, stamp in observation.image_stamps_ns.items():
        if stamp < 0:
            return f"no image from camera {name!r} yet"
        if now - stamp > limit_ns:
            return f"camera {name!r} image older than {safety.stale_s:g} s"
    return None
