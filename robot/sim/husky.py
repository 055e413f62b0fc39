"""The simulated Husky: a skid-steer base at the control rate with GPS, IMU, odometry, cameras."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from types import TracebackType

import numpy as np
import numpy.typing as npt

from robot.sim.render import CameraRig, ImageArray
from robot.sim.site import Site
from robot.sim.truth import Hazard, TruthGrid
from robot.sim.world import World
from topomap.errors import ConfigError
from topomap.geometry.frames import (
    make_transform,
    quaternion_from_rotation,
    rotation_from_rpy,
    transform_points,
)
from topomap.geometry.geodesy import LocalFrame
from topomap.robot_config import RobotConfig

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

GRAVITY_MPS2 = 9.81


@dataclass(frozen=True, slots=True)
class HuskyConfig:
    """Motion limits and sensor noise of the simulated base."""

    control_hz: float = 5.0
    """Rate of commands and of every sensor (the paper records at 5 Hz)."""
    substeps: int = 5
    """Integration and collision steps per control period."""
    v_min_mps: float = 0.0
    v_max_mps: float = 1.0
    omega_min_radps: float = -1.0
    omega_max_radps: float = 1.0
    accel_mps2: float = 1.5
    """Largest change of linear velocity per second."""
    angular_accel_radps2: float = 3.0
    """Largest change of angular velocity per second."""
    gps_noise_m: float = 0.02
    """Horizontal GPS error (1 sigma): RTK is a few cm, plain GPS about 1 m."""
    gps_noise_up_m: float = 0.04
    gps_correlation_s: float = 5.0
    """Correlation time of the GPS error (first-order Gauss-Markov); 0 for white noise."""
    imu_noise_rad: float = 0.003
    """Orientation error of the IMU (1 sigma, per axis)."""
    odom_scale_error: float = 0.02
    """1-sigma scale error of the wheel odometry, drawn once per run (skid-steer slip)."""
    odom_omega_noise_radps: float = 0.02

    def __post_init__(self) -> None:
        if not (math.isfinite(self.control_hz) and self.control_hz > 0):
            raise ConfigError(f"HuskyConfig.control_hz={self.control_hz!r} must be positive")
        if self.substeps < 1:
            raise ConfigError(f"HuskyConfig.substeps={self.substeps!r} must be >= 1")
        if not (self.v_min_mps < self.v_max_mps and self.omega_min_radps < self.omega_max_radps):
            raise ConfigError(
                f"velocity limits v in [{self.v_min_mps}, {self.v_max_mps}], omega in "
                f"[{self.omega_min_radps}, {self.omega_max_radps}] must be non-empty"
            )
        for name in (
            "accel_mps2", "angular_accel_radps2", "gps_noise_m", "gps_noise_up_m",
            "gps_correlation_s", "imu_noise_rad", "odom_scale_error", "odom_omega_noise_radps",
        ):  # fmt: skip
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"HuskyConfig.{name}={value!r} must be >= 0")

    @classmethod
    def from_robot(cls, robot: RobotConfig, gps_noise_m: float = 0.02) -> HuskyConfig:
        """The config with ``robot``'s control rate and velocity limits."""
        return cls(
            control_hz=robot.control_hz,
            v_min_mps=robot.limits.v_min_mps,
            v_max_mps=robot.limits.v_max_mps,
            omega_min_radps=robot.limits.omega_min_radps,
            omega_max_radps=robot.limits.omega_max_radps,
            gps_noise_m=gps_noise_m,
            gps_noise_up_m=2.0 * gps_noise_m,
        )

    @property
    def period_ns(self) -> int:
        """One control period."""
        return round(1e9 / self.control_hz)


@dataclass(frozen=True, slots=True)
class SimGpsFix:
    """A NavSatFix of the simulated antenna, with its noise variance, as recordings store it.

    :class:`robot.backends.base.GpsReading` is the stamped fix the explorer reads, and
    :class:`topomap.ingest.messages.GpsFix` a NavSatFix read back from a recording.
    """

    lat_deg: float
    lon_deg: float
    alt_m: float
    variance_m2: tuple[float, float, float]
    """East, north, up."""


@dataclass(frozen=True, slots=True)
class SimObservation:
    """Every simulated sensor at one control tick, as recordings store them.

    :class:`robot.backends.sim.SimBackend` turns it into the explorer's
    :class:`robot.backends.base.Observation`.
    """

    stamp_ns: int
    gps: SimGpsFix
    imu_orientation_xyzw: FloatArray
    """(4,) base_link in ENU (the site frame), with noise."""
    imu_angular_velocity_radps: FloatArray
    """(3,) in base_link."""
    imu_linear_acceleration_mps2: FloatArray
    """(3,) specific force in base_link (gravity included)."""
    odom_position_m: FloatArray
    """(3,) wheel odometry in the odom frame (starts at zero, drifts)."""
    odom_orientation_xyzw: FloatArray
    """(4,) wheel odometry heading in the odom frame."""
    odom_v_mps: float
    odom_omega_radps: float
    images: dict[str, ImageArray] = field(default_factory=dict)
    """Camera name -> (H, W, 3) RGB; empty when not rendered."""


@dataclass(frozen=True, slots=True)
class StepReport:
    """The outcome of one control period."""

    stamp_ns: int
    """Time at the end of the period."""
    T_world_robot: FloatArray
    """(4, 4) true pose of base_link in the site frame."""
    v_mps: float
    """True linear velocity at the end of the period."""
    omega_radps: float
    is_collision: bool
    """The chassis hit an obstacle during the period and was stopped short of it."""
    hit_geoms: tuple[str, ...]
    """Names of the obstacles hit."""
    hazard: Hazard
    """Hazard under the robot's centre at the end of the period."""
    is_safe: bool
    """The ground truth allows the robot's centre where it ended."""


def pose_on_terrain(site: Site, x_m: float, y_m: float, yaw_rad: float) -> FloatArray:
    """``T_world_robot`` (4, 4) of base_link resting on the ground at (x, y) facing ``yaw_rad``."""
    xy = np.array([[x_m, y_m]])
    n = site.normal_at(xy)[0]
    heading = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
    x_axis = heading - float(heading @ n) * n
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(n, x_axis)
    R = np.stack([x_axis, y_axis, n], axis=1)
    return make_transform(R, np.array([x_m, y_m, float(site.height_at(xy)[0])]))


class SimHusky:
    """The robot in a :class:`World`: ``command`` drives one control period, ``observe`` senses.

    Use as a context manager, or call :meth:`close`, to free the camera renderer.
    """

    def __init__(
        self,
        world: World,
        truth: TruthGrid,
        robot: RobotConfig,
        rng: np.random.Generator,
        config: HuskyConfig | None = None,
        start_yaw_rad: float = 0.0,
        start_xy: FloatArray | None = None,
        start_time_ns: int = 0,
        has_cameras: bool = True,
    ) -> None:
        self.world = world
        self.truth = truth
        self.robot = robot
        self.config = config or HuskyConfig.from_robot(robot)
        self._rng = rng
        self._frame = LocalFrame(world.site.origin)
        start = world.site.centre_m if start_xy is None else np.asarray(start_xy, dtype=float)
        self._x, self._y, self._yaw = float(start[0]), float(start[1]), float(start_yaw_rad)
        self._v = 0.0
        self._omega = 0.0
        self._stamp_ns = start_time_ns
        self._gps_error = np.zeros(3)
        self._odom = np.zeros(3)
        """x, y, yaw of the odometry in its own frame."""
        self._odom_scale = 1.0 + float(rng.normal(0.0, self.config.odom_scale_error))
        self._odom_v = 0.0
        self._odom_omega = 0.0
        self._prev_v = 0.0
        self._rig: CameraRig | None = None
        if has_cameras:
            intr = robot.cameras[0].intrinsics
            width, height = (intr.width, intr.height) if intr is not None else (224, 224)
            self._rig = CameraRig(world, width=width, height=height)
        self._T = pose_on_terrain(world.site, self._x, self._y, self._yaw)
        world.set_pose(self._T)

    @property
    def stamp_ns(self) -> int:
        """Simulated time now."""
        return self._stamp_ns

    @property
    def T_world_robot(self) -> FloatArray:
        """(4, 4) true pose of base_link in the site frame."""
        return self._T.copy()

    @property
    def xy_yaw(self) -> tuple[float, float, float]:
        """True planar pose: x, y (m, site frame) and heading (rad from east)."""
        return self._x, self._y, self._yaw

    def command(self, v_mps: float, omega_radps: float) -> StepReport:
        """Drive one control period with velocities clipped to the limits; stop at obstacles."""
        cfg = self.config
        v_cmd = min(max(float(v_mps), cfg.v_min_mps), cfg.v_max_mps)
        omega_cmd = min(max(float(omega_radps), cfg.omega_min_radps), cfg.omega_max_radps)
        dt = 1.0 / cfg.control_hz / cfg.substeps
        hits: set[str] = set()
        self._prev_v = self._v
        for _ in range(cfg.substeps):
            dv = min(max(v_cmd - self._v, -cfg.accel_mps2 * dt), cfg.accel_mps2 * dt)
            dw = min(
                max(omega_cmd - self._omega, -cfg.angular_accel_radps2 * dt),
                cfg.angular_accel_radps2 * dt,
            )
            v, omega = self._v + dv, self._omega + dw
            yaw = self._yaw + omega * dt
            mid = self._yaw + 0.5 * omega * dt
            x = self._x + v * dt * math.cos(mid)
            y = self._y + v * dt * math.sin(mid)
            T = pose_on_terrain(self.world.site, x, y, yaw)
            self.world.set_pose(T)
            contacts = self.world.chassis_contacts()
            if contacts:
                hits.update(self.world.model.geom(g).name for g in contacts)
                self.world.set_pose(self._T)
                self._v = self._omega = 0.0
                break
            self._x, self._y, self._yaw, self._v, self._omega, self._T = x, y, yaw, v, omega, T
            self._integrate_odometry(v, omega, dt)
        self._stamp_ns += cfg.period_ns
        xy = np.array([[self._x, self._y]])
        hazard = Hazard(int(self.truth.hazard_at(xy)[0]))
        is_safe = bool(self.truth.is_traversable(xy)[0])
        if hits:
            logger.debug("collision at %.2f, %.2f with %s", self._x, self._y, sorted(hits))
        return StepReport(
            stamp_ns=self._stamp_ns,
            T_world_robot=self._T.copy(),
            v_mps=self._v,
            omega_radps=self._omega,
            is_collision=bool(hits),
            hit_geoms=tuple(sorted(hits)),
            hazard=hazard,
            is_safe=is_safe,
        )

    def _integrate_odometry(self, v: float, omega: float, dt: float) -> None:
        v_meas = v * self._odom_scale
        omega_meas = omega + float(self._rng.normal(0.0, self.config.odom_omega_noise_radps))
        mid = self._odom[2] + 0.5 * omega_meas * dt
        self._odom += np.array(
            [v_meas * dt * math.cos(mid), v_meas * dt * math.sin(mid), omega_meas * dt]
        )
        self._odom_v, self._odom_omega = v_meas, omega_meas

    def _gps(self) -> SimGpsFix:
        cfg = self.config
        sigma = np.array([cfg.gps_noise_m, cfg.gps_noise_m, cfg.gps_noise_up_m])
        dt = 1.0 / cfg.control_hz
        a = math.exp(-dt / cfg.gps_correlation_s) if cfg.gps_correlation_s > 0 else 0.0
        self._gps_error = a * self._gps_error + math.sqrt(
            1 - a * a
        ) * sigma * self._rng.standard_normal(3)
        antenna = transform_points(self._T, self.robot.gps_antenna_m[None, :])[0] + self._gps_error
        lat, lon, alt = self._frame.to_wgs84(antenna)
        var = sigma**2
        return SimGpsFix(
            float(lat), float(lon), float(alt), (float(var[0]), float(var[1]), float(var[2]))
        )

    def observe(self, with_images: bool = True) -> SimObservation:
        """Sensor readings at the current time; images only when asked and cameras exist."""
        cfg = self.config
        noise = self._rng.normal(0.0, cfg.imu_noise_rad, 3)
        R_imu = self._T[:3, :3] @ rotation_from_rpy(
            float(noise[0]), float(noise[1]), float(noise[2])
        )
        accel_forward = (self._v - self._prev_v) * cfg.control_hz
        gravity_body = self._T[:3, :3].T @ np.array([0.0, 0.0, GRAVITY_MPS2])
        accel = gravity_body + np.array([accel_forward, self._v * self._omega, 0.0])
        images = self._rig.render() if (with_images and self._rig is not None) else {}
        ox, oy, oyaw = self._odom
        return SimObservation(
            stamp_ns=self._stamp_ns,
            gps=self._gps(),
            imu_orientation_xyzw=quaternion_from_rotation(R_imu),
            imu_angular_velocity_radps=np.array([0.0, 0.0, self._omega]),
            imu_linear_acceleration_mps2=accel,
            odom_position_m=np.array([ox, oy, 0.0]),
            odom_orientation_xyzw=np.array([0.0, 0.0, math.sin(oyaw / 2), math.cos(oyaw / 2)]),
            odom_v_mps=self._odom_v,
            odom_omega_radps=self._odom_omega,
            images=images,
        )

    def close(self) -> None:
        """Free the renderer."""
        if self._rig is not None:
            self._rig.close()
            self._rig = None

    def __enter__(self) -> SimHusky:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
