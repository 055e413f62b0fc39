"""The simulator as a robot backend, with a supervisor standing in for the human of test runs.

The supervisor watches the true state after every command. When the robot collides or its
centre enters ground the truth calls untraversable (water, steep slope, too close to an
obstacle), it intervenes as the paper's human did: it stops the robot, puts it back on safe
ground it drove about a metre earlier, and reports an :class:`Intervention` with the cause.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass
from types import TracebackType
from typing import Self

import numpy as np
import numpy.typing as npt

from robot.backends.base import GpsReading, Intervention, Observation
from robot.sim.husky import HuskyConfig, SimHusky, StepReport
from robot.sim.render import CameraRig
from robot.sim.site import Site
from robot.sim.truth import Hazard, TruthGrid, compute_truth
from robot.sim.world import World, build_world
from topomap.errors import ConfigError
from topomap.robot_config import RobotConfig

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class SupervisorConfig:
    """When and how the simulated human intervenes."""

    is_enabled: bool = True
    step_back_m: float = 1.0
    """The robot is put back where it was this far (driven distance) before the incident."""
    put_back_clearance_m: float = 0.8
    """...and where it can turn on the spot: this far from every hazard (half its diagonal,
    0.6 m, plus room for the collision hull and a turn that drifts)."""
    search_back_m: float = 5.0
    """Where no pose in the first ``step_back_m`` + this has that clearance, the roomiest one."""


@dataclass(frozen=True, slots=True)
class SimFaults:
    """Sensor failures to inject, for testing the explorer's safety stops."""

    gps_dropout_after_s: float | None = None
    """From this simulated time on, the GPS fix stops updating."""
    camera_dropout_after_s: float | None = None
    """From this simulated time on, no camera delivers new images."""


@dataclass(frozen=True, slots=True)
class _SafePose:
    x_m: float
    y_m: float
    yaw_rad: float
    odometer_m: float


class SimBackend:
    """A :class:`~robot.backends.base.RobotBackend` over the MuJoCo simulator in ``robot.sim``.

    Time is simulated: each :meth:`command` advances it by one control period, so the
    explorer runs as fast as the computer allows.
    """

    def __init__(
        self,
        site: Site,
        robot: RobotConfig,
        seed: int,
        *,
        start_yaw_rad: float = 0.0,
        supervisor: SupervisorConfig | None = None,
        faults: SimFaults | None = None,
        husky: HuskyConfig | None = None,
    ) -> None:
        """Build the world of ``site`` with the robot at its centre.

        Args:
            site: the site to explore.
            robot: the robot config (cameras, GPS antenna, limits, control rate).
            seed: seed of the sensor noise.
            start_yaw_rad: initial heading.
            supervisor: the simulated human; enabled by default.
            faults: sensor failures to inject; none by default.
            husky: motion limits and noise; from ``robot`` by default.
        """
        if not robot.cameras:
            raise ConfigError(f"robot {robot.name!r} has no cameras; the explorer needs images")
        self.site = site
        self.robot = robot
        self.truth: TruthGrid = compute_truth(site)
        self.world: World = build_world(site, robot)
        self.supervisor = supervisor or SupervisorConfig()
        self.faults = faults or SimFaults()
        self._husky_config = husky or HuskyConfig.from_robot(robot)
        self._rng = np.random.default_rng(seed)
        intr = robot.cameras[0].intrinsics
        width, height = (intr.width, intr.height) if intr is not None else (224, 224)
        self._rig: CameraRig | None = CameraRig(self.world, width=width, height=height)
        self.husky = self._place(site.centre_m, start_yaw_rad, 0)
        self._pending: list[Intervention] = []
        self._history: deque[_SafePose] = deque(maxlen=600)
        self.odometer_m = 0.0
        """True distance driven."""
        self.turned_rad = 0.0
        """True total absolute heading change."""
        self.interventions: list[Intervention] = []
        self.track: list[tuple[int, float, float, float]] = []
        """True (stamp_ns, x, y, yaw) after every command, site frame."""
        self._last_gps: GpsReading | None = None
        self._last_image_ns = 0
        self._remember()

    @property
    def camera_names(self) -> tuple[str, ...]:
        """The cameras, in the robot config's order."""
        return self.robot.camera_names

    @property
    def stamp_ns(self) -> int:
        """Simulated time now."""
        return self.husky.stamp_ns

    def _place(self, xy: FloatArray, yaw_rad: float, stamp_ns: int) -> SimHusky:
        return SimHusky(
            self.world,
            self.truth,
            self.robot,
            self._rng,
            self._husky_config,
            start_yaw_rad=yaw_rad,
            start_xy=np.asarray(xy, dtype=np.float64),
            start_time_ns=stamp_ns,
            has_cameras=False,
        )

    def _remember(self) -> None:
        x, y, yaw = self.husky.xy_yaw
        self._history.append(_SafePose(x, y, yaw, self.odometer_m))

    def _is_dropped(self, after_s: float | None) -> bool:
        return after_s is not None and self.stamp_ns * 1e-9 >= after_s

    def observe(self, with_images: bool = False) -> Observation:
        """Sensor readings now; images rendered only when ``with_images``."""
        raw = self.husky.observe(with_images=False)
        if self._last_gps is None or not self._is_dropped(self.faults.gps_dropout_after_s):
            fix = raw.gps
            self._last_gps = GpsReading(raw.stamp_ns, fix.lat_deg, fix.lon_deg, fix.alt_m)
        images = {}
        if not self._is_dropped(self.faults.camera_dropout_after_s):
            self._last_image_ns = raw.stamp_ns
            if with_images and self._rig is not None:
                images = self._rig.render()
        pending, self._pending = tuple(self._pending), []
        return Observation(
            stamp_ns=raw.stamp_ns,
            gps=self._last_gps,
            imu_orientation_xyzw=raw.imu_orientation_xyzw,
            imu_stamp_ns=raw.stamp_ns,
            v_mps=raw.odom_v_mps,
            omega_radps=raw.odom_omega_radps,
            image_stamps_ns=dict.fromkeys(self.camera_names, self._last_image_ns),
            images=images,
            interventions=pending,
        )

    def command(self, v_mps: float, omega_radps: float) -> None:
        """Drive one control period; the supervisor may intervene afterwards."""
        x0, y0, yaw0 = self.husky.xy_yaw
        report = self.husky.command(v_mps, omega_radps)
        x1, y1, yaw1 = self.husky.xy_yaw
        self.track.append((report.stamp_ns, x1, y1, yaw1))
        self.odometer_m += math.hypot(x1 - x0, y1 - y0)
        self.turned_rad += abs((yaw1 - yaw0 + math.pi) % (2 * math.pi) - math.pi)
        cause = self._incident(report)
        if cause is None:
            self._remember()
            return
        if not self.supervisor.is_enabled:
            return
        back = self._step_back()
        logger.info(
            "supervisor: %s at (%.2f, %.2f); robot put back at (%.2f, %.2f)",
            cause, x1, y1, back.x_m, back.y_m,
        )  # fmt: skip
        intervention = Intervention(report.stamp_ns, cause)
        self._pending.append(intervention)
        self.interventions.append(intervention)
        self.husky = self._place(np.array([back.x_m, back.y_m]), back.yaw_rad, report.stamp_ns)

    @staticmethod
    def _incident(report: StepReport) -> str | None:
        if report.is_collision:
            return f"collision with {', '.join(report.hit_geoms)}"
        if not report.is_safe:
            hazard = report.hazard.name.lower() if report.hazard is not Hazard.NONE else "obstacle"
            return f"unsafe ground ({hazard})"
        return None

    def _step_back(self) -> _SafePose:
        """The latest remembered pose far enough back and roomy enough to turn in.

        Where none within ``search_back_m`` further back is roomy enough, the roomiest of them.
        """
        config = self.supervisor
        target = self.odometer_m - config.step_back_m
        roomiest: tuple[float, _SafePose] | None = None
        for pose in reversed(self._history):
            if pose.odometer_m > target:
                continue
            if pose.odometer_m < target - config.search_back_m:
                break
            rc = self.truth.cell_of(np.array([[pose.x_m, pose.y_m]]))[0]
            clearance = float(self.truth.clearance_m[rc[0], rc[1]])
            if clearance >= config.put_back_clearance_m:
                return pose
            if roomiest is None or clearance > roomiest[0]:
                roomiest = (clearance, pose)
        return roomiest[1] if roomiest is not None else self._history[0]

    def close(self) -> None:
        """Free the renderer; safe to call twice."""
        if self._rig is not None:
            self._rig.close()
            self._rig = None

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
