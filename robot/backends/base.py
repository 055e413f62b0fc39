"""The robot backend protocol: what the explorer reads from and sends to a robot.

A backend is a simulator (:mod:`robot.backends.sim`) or a ROS node (:mod:`robot.backends.ros1`,
:mod:`robot.backends.ros2`). The explorer depends on this protocol only. Times are nanoseconds
on the backend's clock (simulated time in the simulator, ROS time on a robot).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import TracebackType
from typing import Protocol, Self

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
ImageArray = npt.NDArray[np.uint8]

INTERVENTION_TOPIC = "/topomap/intervention"
"""Where a ROS robot's operator reports an intervention: std_msgs/String, the cause."""


@dataclass(frozen=True, slots=True)
class GpsReading:
    """The latest GPS fix of the antenna, as the explorer reads it from any backend.

    Not to be confused with :class:`topomap.ingest.messages.GpsFix` (a NavSatFix read from a
    recording, with status and covariance) or :class:`robot.sim.husky.SimGpsFix` (the
    simulator's raw fix).
    """

    stamp_ns: int
    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True, slots=True)
class Intervention:
    """A human (or the simulator's supervisor) took over: stopped the robot, maybe moved it."""

    stamp_ns: int
    cause: str
    """Free text from the operator or supervisor, e.g. ``'collision'``, ``'water'``."""


@dataclass(frozen=True, slots=True)
class Observation:
    """What the robot reports at one control tick."""

    stamp_ns: int
    """The backend's clock now."""
    gps: GpsReading | None
    """None until the first fix."""
    imu_orientation_xyzw: FloatArray | None
    """(4,) base_link in ENU, from the IMU; None until the first message."""
    imu_stamp_ns: int
    """Time of the IMU reading; -1 before the first."""
    v_mps: float
    """Measured linear velocity (odometry)."""
    omega_radps: float
    """Measured angular velocity."""
    image_stamps_ns: dict[str, int]
    """Camera name -> time of its latest image (-1 before the first), whether decoded or not."""
    images: dict[str, ImageArray] = field(default_factory=dict)
    """Camera name -> (H, W, 3) RGB, only when asked for with ``with_images=True``."""
    interventions: tuple[Intervention, ...] = ()
    """Interventions since the previous observation."""


class RobotBackend(Protocol):
    """A robot the explorer can drive: observe, command, close. Use as a context manager."""

    @property
    def camera_names(self) -> tuple[str, ...]:
        """The cameras, in the robot config's order."""
        ...

    def observe(self, with_images: bool = False) -> Observation:
        """The latest readings; decoded images only when ``with_images``."""
        ...

    def command(self, v_mps: float, omega_radps: float) -> None:
        """Send a velocity command for the next control period (the backend advances time)."""
        ...

    def close(self) -> None:
        """Stop the robot and free resources; safe to call twice."""
        ...

    def __enter__(self) -> Self: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...
