"""Robot configuration: one YAML file per robot (topics, cameras, limits, map parameters).

Example (see ``data/robots/``)::

    name: husky-oakd
    topics: {gps: /gps/fix, imu: /imu/data, odom: /odometry/filtered, cmd: /cmd_vel}
    cameras:
      front:
        topic: /oak_front/image/compressed
        info_topic: /oak_front/camera_info        # optional
        intrinsics: {width: 4056, height: 3040, fx: 2413.9, fy: 2413.9, cx: 2033.8,
                     cy: 1516.8, distortion: none, coeffs: []}   # optional with info_topic
        extrinsics: {xyz_m: [0.2985, 0, 0], ypr_deg: [0, 0, 0]}
    gps_antenna_m: [0, 0, 1.0]
    map: {node_spacing_m: 1.0, neighbour_radius_m: 3.0, image_tolerance_s: 0.1}
    frontiers: {cell_size_m: 2.0, zone_cells: 10}
    limits: {v_min_mps: 0.0, v_max_mps: 1.0, omega_min_radps: -1.0, omega_max_radps: 1.0}
    control_hz: 5

``ypr_deg`` is the camera's viewing direction in base_link: yaw 0 looks along +x (forward),
90 looks left (+y); positive pitch tilts it down; roll turns it about its axis. The optical
frame (z forward, x right, y down) is derived from it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt
import yaml

from topomap.config import FrontierConfig, MapConfig
from topomap.errors import ConfigError, RobotConfigError
from topomap.geometry.camera import CameraModel, Distortion
from topomap.geometry.frames import R_BODY_OPTICAL, make_transform, rotation_from_rpy

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Intrinsics:
    """Lens and image size of a camera, before it is placed on the robot."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: Distortion = Distortion.NONE
    coeffs: tuple[float, ...] = ()


@dataclass(frozen=True, slots=True)
class CameraSpec:
    """One camera of the robot: where its images come from and where it sits."""

    name: str
    topic: str
    T_base_camera: FloatArray
    """(4, 4) optical frame in base_link."""
    info_topic: str | None = None
    intrinsics: Intrinsics | None = None
    """None when intrinsics must come from ``info_topic`` (sensor_msgs/CameraInfo)."""

    def model(self, intrinsics: Intrinsics | None = None) -> CameraModel:
        """The full camera model, with ``intrinsics`` overriding the configured ones."""
        chosen = intrinsics or self.intrinsics
        if chosen is None:
            raise ConfigError(
                f"camera {self.name!r} has no intrinsics in the robot config and none were "
                f"read from its info topic {self.info_topic!r}"
            )
        return CameraModel(
            name=self.name,
            width=chosen.width,
            height=chosen.height,
            fx=chosen.fx,
            fy=chosen.fy,
            cx=chosen.cx,
            cy=chosen.cy,
            distortion=chosen.distortion,
            coeffs=chosen.coeffs,
            T_base_camera=self.T_base_camera,
        )


@dataclass(frozen=True, slots=True)
class Topics:
    """ROS topic names of the robot's non-camera sensors and command."""

    gps: str | None = "/gps/fix"
    imu: str | None = "/imu/data"
    odom: str | None = "/odom"
    cmd: str | None = "/cmd_vel"


@dataclass(frozen=True, slots=True)
class VelocityLimits:
    """The action space: linear and angular velocity bounds."""

    v_min_mps: float = 0.0
    v_max_mps: float = 1.0
    omega_min_radps: float = -1.0
    omega_max_radps: float = 1.0

    def __post_init__(self) -> None:
        if not self.v_min_mps < self.v_max_mps:
            raise ConfigError(
                f"v_min_mps={self.v_min_mps} must be below v_max_mps={self.v_max_mps}"
            )
        if not self.omega_min_radps < self.omega_max_radps:
            raise ConfigError(
                f"omega_min_radps={self.omega_min_radps} must be below "
                f"omega_max_radps={self.omega_max_radps}"
            )


@dataclass(frozen=True, slots=True)
class RobotConfig:
    """Everything topomap needs to know about one robot."""

    name: str
    cameras: tuple[CameraSpec, ...]
    topics: Topics = field(default_factory=Topics)
    gps_antenna_m: FloatArray = field(default_factory=lambda: np.zeros(3))
    """(3,) GPS antenna position in base_link; fixes are moved by it to get base_link."""
    map: MapConfig = field(default_factory=MapConfig)
    frontiers: FrontierConfig = field(default_factory=FrontierConfig)
    limits: VelocityLimits = field(default_factory=VelocityLimits)
    control_hz: float = 5.0
    base_frame: str = "base_link"
    source: Path | None = None
    """The YAML file this came from, if any."""

    def camera(self, name: str) -> CameraSpec:
        """The camera called ``name``."""
        for spec in self.cameras:
            if spec.name == name:
                return spec
        raise ConfigError(
            f"robot {self.name!r} has no camera {name!r}; cameras: {[c.name for c in self.cameras]}"
        )

    @property
    def camera_names(self) -> tuple[str, ...]:
        """Camera names in config order (for the paper's robot: left, front, right)."""
        return tuple(c.name for c in self.cameras)


class _Reader:
    """Reads typed fields from a YAML mapping, naming file, field and value on error."""

    def __init__(self, path: Path | None) -> None:
        self.path = path

    def fail(self, where: str, problem: str) -> RobotConfigError:
        return RobotConfigError(self.path, where, problem)

    def mapping(self, data: object, where: str, allowed: set[str]) -> Mapping[str, object]:
        if not isinstance(data, Mapping):
            raise self.fail(where, f"must be a mapping, got {data!r}")
        unknown = set(map(str, data)) - allowed
        if unknown:
            raise self.fail(where, f"unknown keys {sorted(unknown)}; known: {sorted(allowed)}")
        return data

    def number(self, data: object, where: str) -> float:
        if isinstance(data, bool) or not isinstance(data, int | float) or not math.isfinite(data):
            raise self.fail(where, f"must be a finite number, got {data!r}")
        return float(data)

    def integer(self, data: object, where: str) -> int:
        if isinstance(data, bool) or not isinstance(data, int):
            raise self.fail(where, f"must be an integer, got {data!r}")
        return data

    def text(self, data: object, where: str) -> str:
        if not isinstance(data, str) or not data:
            raise self.fail(where, f"must be a non-empty string, got {data!r}")
        return data

    def vector(self, data: object, where: str, size: int) -> FloatArray:
        if not isinstance(data, list | tuple) or len(data) != size:
            raise self.fail(where, f"must be a list of {size} numbers, got {data!r}")
        return np.array([self.number(v, f"{where}[{i}]") for i, v in enumerate(data)])

    def dataclass_fields(
        self, data: object, where: str, fields: dict[str, type]
    ) -> dict[str, float | int]:
        block = self.mapping(data, where, set(fields))
        out: dict[str, float | int] = {}
        for key, kind in fields.items():
            if key in block:
                value = block[key]
                out[key] = (
                    self.integer(value, f"{where}.{key}")
                    if kind is int
                    else self.number(value, f"{where}.{key}")
                )
        return out


def _parse_intrinsics(r: _Reader, data: object, where: str) -> Intrinsics:
    block = r.mapping(
        data, where, {"width", "height", "fx", "fy", "cx", "cy", "distortion", "coeffs"}
    )
    for key in ("width", "height", "fx", "fy", "cx", "cy"):
        if key not in block:
            raise r.fail(f"{where}.{key}", "is required")
    distortion_name = block.get("distortion", "none")
    try:
        distortion = Distortion(distortion_name)
    except ValueError:
        raise r.fail(
            f"{where}.distortion",
            f"{distortion_name!r} is not a distortion model; choose one of "
            f"{[d.value for d in Distortion]}",
        ) from None
    coeffs_data = block.get("coeffs", [])
    if not isinstance(coeffs_data, list):
        raise r.fail(f"{where}.coeffs", f"must be a list of numbers, got {coeffs_data!r}")
    coeffs = tuple(r.number(c, f"{where}.coeffs[{i}]") for i, c in enumerate(coeffs_data))
    return Intrinsics(
        width=r.integer(block["width"], f"{where}.width"),
        height=r.integer(block["height"], f"{where}.height"),
        fx=r.number(block["fx"], f"{where}.fx"),
        fy=r.number(block["fy"], f"{where}.fy"),
        cx=r.number(block["cx"], f"{where}.cx"),
        cy=r.number(block["cy"], f"{where}.cy"),
        distortion=distortion,
        coeffs=coeffs,
    )


def camera_extrinsics(xyz_m: FloatArray, ypr_deg: FloatArray) -> FloatArray:
    """``T_base_camera`` (4, 4) of a camera at ``xyz_m`` looking along yaw/pitch/roll (deg)."""
    yaw, pitch, roll = np.radians(ypr_deg)
    R_base_body = rotation_from_rpy(float(roll), float(pitch), float(yaw))
    return make_transform(R_base_body @ R_BODY_OPTICAL, np.asarray(xyz_m, dtype=np.float64))


def _parse_camera(r: _Reader, name: str, data: object) -> CameraSpec:
    where = f"cameras.{name}"
    block = r.mapping(data, where, {"topic", "info_topic", "intrinsics", "extrinsics"})
    if "topic" not in block:
        raise r.fail(f"{where}.topic", "is required")
    topic = r.text(block["topic"], f"{where}.topic")
    info_topic = (
        r.text(block["info_topic"], f"{where}.info_topic") if "info_topic" in block else None
    )
    intrinsics = (
        _parse_intrinsics(r, block["intrinsics"], f"{where}.intrinsics")
        if block.get("intrinsics") is not None
        else None
    )
    if intrinsics is None and info_topic is None:
        raise r.fail(where, "needs intrinsics or an info_topic to read them from")
    ext = r.mapping(block.get("extrinsics", {}), f"{where}.extrinsics", {"xyz_m", "ypr_deg"})
    xyz = r.vector(ext.get("xyz_m", [0, 0, 0]), f"{where}.extrinsics.xyz_m", 3)
    ypr = r.vector(ext.get("ypr_deg", [0, 0, 0]), f"{where}.extrinsics.ypr_deg", 3)
    spec = CameraSpec(
        name=name,
        topic=topic,
        T_base_camera=camera_extrinsics(xyz, ypr),
        info_topic=info_topic,
        intrinsics=intrinsics,
    )
    if intrinsics is not None:
        try:
            spec.model()
        except ConfigError as err:
            raise r.fail(f"{where}.intrinsics", str(err)) from err
    return spec


_TOP_KEYS = {
    "name",
    "topics",
    "cameras",
    "gps_antenna_m",
    "map",
    "frontiers",
    "limits",
    "control_hz",
    "base_frame",
}


def parse_robot_config(data: object, path: Path | None = None) -> RobotConfig:
    """A validated :class:`RobotConfig` from parsed YAML ``data`` (``path`` names it in errors)."""
    r = _Reader(path)
    top = r.mapping(data, "<top>", _TOP_KEYS)
    if "name" not in top:
        raise r.fail("name", "is required")
    cameras_raw = top.get("cameras") or {}
    if not isinstance(cameras_raw, Mapping):
        raise r.fail("cameras", f"must map camera names to camera settings, got {cameras_raw!r}")
    cameras_data = r.mapping(cameras_raw, "cameras", {str(k) for k in cameras_raw})
    cameras = tuple(_parse_camera(r, str(name), spec) for name, spec in cameras_data.items())
    topics_block = r.mapping(top.get("topics", {}), "topics", {"gps", "imu", "odom", "cmd"})
    topics = Topics(
        **{
            key: (None if topics_block[key] is None else r.text(topics_block[key], f"topics.{key}"))
            for key in topics_block
        }
    )
    try:
        map_config = MapConfig(
            **r.dataclass_fields(
                top.get("map", {}),
                "map",
                {"node_spacing_m": float, "neighbour_radius_m": float, "image_tolerance_s": float},
            )
        )
        frontier_fields = r.dataclass_fields(
            top.get("frontiers", {}), "frontiers", {"cell_size_m": float, "zone_cells": int}
        )
        default_frontiers = FrontierConfig()
        frontiers = FrontierConfig(
            cell_size_m=float(frontier_fields.get("cell_size_m", default_frontiers.cell_size_m)),
            zone_cells=int(frontier_fields.get("zone_cells", default_frontiers.zone_cells)),
        )
        limits = VelocityLimits(
            **r.dataclass_fields(
                top.get("limits", {}),
                "limits",
                {
                    "v_min_mps": float,
                    "v_max_mps": float,
                    "omega_min_radps": float,
                    "omega_max_radps": float,
                },
            )
        )
    except RobotConfigError:
        raise
    except ConfigError as err:
        raise RobotConfigError(path, "map/frontiers/limits", str(err)) from err
    control_hz = r.number(top.get("control_hz", 5.0), "control_hz")
    if control_hz <= 0:
        raise r.fail("control_hz", f"must be positive, got {control_hz}")
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise r.fail("cameras", f"camera names must be unique, got {names}")
    return RobotConfig(
        name=r.text(top["name"], "name"),
        cameras=cameras,
        topics=topics,
        gps_antenna_m=r.vector(top.get("gps_antenna_m", [0, 0, 0]), "gps_antenna_m", 3),
        map=map_config,
        frontiers=frontiers,
        limits=limits,
        control_hz=control_hz,
        base_frame=r.text(top.get("base_frame", "base_link"), "base_frame"),
        source=path,
    )


def load_robot_config(path: Path) -> RobotConfig:
    """Read and validate a robot YAML file."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise RobotConfigError(path, "<file>", f"cannot be read: {err.strerror}") from err
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise RobotConfigError(path, "<file>", f"is not valid YAML: {err}") from err
    return parse_robot_config(data, path)


def robot_config_to_dict(config: RobotConfig) -> dict[str, object]:
    """A JSON/YAML-ready description of ``config`` that :func:`parse_robot_config` reads back."""
    cameras: dict[str, object] = {}
    for spec in config.cameras:
        entry: dict[str, object] = {"topic": spec.topic}
        if spec.info_topic is not None:
            entry["info_topic"] = spec.info_topic
        if spec.intrinsics is not None:
            i = spec.intrinsics
            entry["intrinsics"] = {
                "width": i.width,
                "height": i.height,
                "fx": i.fx,
                "fy": i.fy,
                "cx": i.cx,
                "cy": i.cy,
                "distortion": i.distortion.value,
                "coeffs": list(i.coeffs),
            }
        entry["extrinsics"] = {
            "xyz_m": spec.T_base_camera[:3, 3].tolist(),
            "ypr_deg": _ypr_of(spec.T_base_camera).tolist(),
        }
        cameras[spec.name] = entry
    return {
        "name": config.name,
        "base_frame": config.base_frame,
        "topics": {
            "gps": config.topics.gps,
            "imu": config.topics.imu,
            "odom": config.topics.odom,
            "cmd": config.topics.cmd,
        },
        "cameras": cameras,
        "gps_antenna_m": config.gps_antenna_m.tolist(),
        "map": {
            "node_spacing_m": config.map.node_spacing_m,
            "neighbour_radius_m": config.map.neighbour_radius_m,
            "image_tolerance_s": config.map.image_tolerance_s,
        },
        "frontiers": {
            "cell_size_m": config.frontiers.cell_size_m,
            "zone_cells": config.frontiers.zone_cells,
        },
        "limits": {
            "v_min_mps": config.limits.v_min_mps,
            "v_max_mps": config.limits.v_max_mps,
            "omega_min_radps": config.limits.omega_min_radps,
            "omega_max_radps": config.limits.omega_max_radps,
        },
        "control_hz": config.control_hz,
    }


def _ypr_of(T_base_camera: FloatArray) -> FloatArray:
    from scipy.spatial.transform import Rotation

    R_base_body = T_base_camera[:3, :3] @ R_BODY_OPTICAL.T
    yaw, pitch, roll = Rotation.from_matrix(R_base_body).as_euler("ZYX", degrees=True)
    return np.array([yaw, pitch, roll])
