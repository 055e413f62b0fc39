"""ROS 1 backend: the explorer in the venv, rospy in a bridge child process under system Python.

rospy comes from Debian (``python3-rospy``) and imports only into ``/usr/bin/python3``; the
explorer needs the venv (numpy, OpenCV, the models). :class:`Ros1Backend` therefore starts
:mod:`robot.backends.ros1_node` with the system Python as a child process, in ``robot`` mode,
and exchanges length-prefixed JSON frames with it over stdin/stdout (the protocol is in that
module's docstring). The node subscribes to the robot config's GPS, IMU, odometry and camera
topics and to an intervention topic (``std_msgs/String``, the operator's cause), and publishes
``geometry_msgs/Twist`` on the command topic. :func:`serve_sim_over_ros1` is the other half:
it publishes the simulator's sensors over ROS through the same node in ``sim`` mode and drives
the simulator with the ``cmd_vel`` it hears, in real time.
"""

from __future__ import annotations

import json
import logging
import os
import selectors
import struct
import subprocess
import threading
import time
from pathlib import Path
from types import TracebackType
from typing import IO, Self

import numpy as np

from robot.backends.base import (
    INTERVENTION_TOPIC,
    GpsReading,
    ImageArray,
    Intervention,
    Observation,
)
from robot.backends.sim import SimBackend
from topomap.codec import decode_rgb, encode_jpeg
from topomap.errors import ConfigError, ImageDecodeError, TopomapError
from topomap.robot_config import RobotConfig

logger = logging.getLogger(__name__)

NODE_SCRIPT = Path(__file__).with_name("ros1_node.py")
"""The bridge node, run by the system Python."""
SYSTEM_PYTHON = Path("/usr/bin/python3")


class BridgeError(TopomapError):
    """The ROS 1 bridge node failed to start or died; the message says what it printed."""


def bridge_config(robot: RobotConfig, intervention_topic: str) -> dict[str, object]:
    """The node's JSON config: topics, camera topics, the intervention topic.

    Raises:
        ConfigError: a topic the bridge needs is missing from the robot config.
    """
    topics = robot.topics
    for name in ("gps", "imu", "cmd"):
        if getattr(topics, name) is None:
            raise ConfigError(
                f"{robot.source or robot.name}: topics.{name} is needed by the ROS 1 backend"
            )
    return {
        "topics": {"gps": topics.gps, "imu": topics.imu, "odom": topics.odom, "cmd": topics.cmd},
        "cameras": {c.name: c.topic for c in robot.cameras},
        "intervention_topic": intervention_topic,
        "base_frame": robot.base_frame,
    }


class _Bridge:
    """The child process and its framed pipe."""

    def __init__(
        self,
        mode: str,
        config: dict[str, object],
        master_uri: str,
        python: Path,
        ready_timeout_s: float,
    ) -> None:
        if not python.exists():
            raise BridgeError(f"{python} not found: the ROS 1 backend needs Debian's python3")
        env = dict(os.environ, ROS_MASTER_URI=master_uri)
        env.pop("PYTHONPATH", None)  # the node must not pick up the venv's packages
        env.pop("PYTHONHOME", None)
        self._process = subprocess.Popen(
            [str(python), str(NODE_SCRIPT), mode, json.dumps(config), "--name", f"topomap_{mode}"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=env,
        )
        self._lock = threading.Lock()
        header, _ = self._read(timeout_s=ready_timeout_s)
        if not header.get("ready"):
            self.close()
            raise BridgeError(f"ROS 1 bridge did not start: {header}")
        logger.info("ROS 1 bridge (%s mode) up, master %s", mode, master_uri)

    def _pipe(self, name: str) -> IO[bytes]:
        pipe = getattr(self._process, name)
        if pipe is None:
            raise BridgeError(f"ROS 1 bridge has no {name}")
        return pipe  # type: ignore[no-any-return]

    def _read_exactly(self, n: int, deadline: float) -> bytes:
        out = self._pipe("stdout")
        chunks: list[bytes] = []
        left = n
        with selectors.DefaultSelector() as sel:
            sel.register(out, selectors.EVENT_READ)
            while left:
                if not sel.select(timeout=max(0.0, deadline - time.monotonic())):
                    raise BridgeError(f"ROS 1 bridge sent nothing for too long{self._stderr()}")
                chunk = os.read(out.fileno(), left)
                if not chunk:
                    raise BridgeError(f"ROS 1 bridge exited{self._stderr()}")
                chunks.append(chunk)
                left -= len(chunk)
        return b"".join(chunks)

    def _stderr(self) -> str:
        if self._process.poll() is None:
            return ""
        err = self._pipe("stderr").read().decode(errors="replace").strip().splitlines()
        return ": " + " | ".join(err[-5:]) if err else ""

    def _read(self, timeout_s: float = 10.0) -> tuple[dict[str, object], bytes]:
        deadline = time.monotonic() + timeout_s
        (size,) = struct.unpack(">I", self._read_exactly(4, deadline))
        header = json.loads(self._read_exactly(size, deadline))
        if not isinstance(header, dict):
            raise BridgeError(f"ROS 1 bridge sent {header!r}, not an object")
        if "error" in header:
            raise BridgeError(f"ROS 1 bridge: {header['error']}")
        images = header.get("images") or []
        total = sum(int(n) for _, _, n in images) if isinstance(images, list) else 0
        return header, self._read_exactly(total, deadline) if total else b""

    def request(
        self, message: dict[str, object], payload: bytes = b""
    ) -> tuple[dict[str, object], bytes]:
        """Send one request (and its payload bytes); return the reply's header and payload."""
        with self._lock:
            stdin = self._pipe("stdin")
            try:
                stdin.write(json.dumps(message).encode() + b"\n" + payload)
                stdin.flush()
            except BrokenPipeError as err:
                raise BridgeError(f"ROS 1 bridge is gone{self._stderr()}") from err
            return self._read()

    def close(self) -> None:
        if self._process.poll() is None:
            try:
                self.request({"op": "close"})
            except (BridgeError, OSError) as err:
                logger.warning("ROS 1 bridge did not close cleanly: %s", err)
            try:
                self._process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait()
        for pipe in (self._process.stdin, self._process.stdout, self._process.stderr):
            if pipe is not None:
                pipe.close()


def _decode(data: bytes, camera: str) -> ImageArray:
    try:
        return decode_rgb(data)
    except ImageDecodeError as err:
        raise BridgeError(f"camera {camera!r}: cannot decode a {len(data)}-byte image") from err


def _number(value: object) -> float:
    if not isinstance(value, int | float):
        raise BridgeError(f"ROS 1 bridge sent {value!r} where a number belongs")
    return float(value)


def observation_from_frame(
    header: dict[str, object], payload: bytes, camera_names: tuple[str, ...]
) -> Observation:
    """The :class:`Observation` in one ``observe`` reply of the bridge node."""
    gps = header.get("gps")
    imu = header.get("imu")
    reading = None
    if isinstance(gps, dict):
        reading = GpsReading(
            int(_number(gps["stamp_ns"])),
            _number(gps["lat_deg"]),
            _number(gps["lon_deg"]),
            _number(gps["alt_m"]),
        )
    images: dict[str, ImageArray] = {}
    offset = 0
    listed = header.get("images")
    for name, _, size in listed if isinstance(listed, list) else []:
        images[str(name)] = _decode(payload[offset : offset + int(size)], str(name))
        offset += int(size)
    stamps = header.get("image_stamps_ns")
    stamps = stamps if isinstance(stamps, dict) else {}
    pending = header.get("interventions")
    return Observation(
        stamp_ns=int(_number(header["stamp_ns"])),
        gps=reading,
        imu_orientation_xyzw=np.array(imu["xyzw"], dtype=np.float64)
        if isinstance(imu, dict)
        else None,
        imu_stamp_ns=int(_number(imu["stamp_ns"])) if isinstance(imu, dict) else -1,
        v_mps=_number(header.get("v_mps", 0.0)),
        omega_radps=_number(header.get("omega_radps", 0.0)),
        image_stamps_ns={name: int(_number(stamps.get(name, -1))) for name in camera_names},
        images=images,
        interventions=tuple(
            Intervention(int(_number(stamp)), str(cause))
            for stamp, cause in (pending if isinstance(pending, list) else [])
        ),
    )


class Ros1Backend:
    """A :class:`~robot.backends.base.RobotBackend` for a robot running ROS 1."""

    def __init__(
        self,
        robot: RobotConfig,
        master_uri: str,
        *,
        intervention_topic: str = INTERVENTION_TOPIC,
        python: Path = SYSTEM_PYTHON,
        ready_timeout_s: float = 30.0,
    ) -> None:
        """Start the bridge node against the ROS master at ``master_uri``.

        Raises:
            BridgeError: the system Python or rospy is missing, or the node did not come up.
        """
        self.robot = robot
        self._bridge: _Bridge | None = _Bridge(
            "robot", bridge_config(robot, intervention_topic), master_uri, python, ready_timeout_s
        )

    @property
    def camera_names(self) -> tuple[str, ...]:
        """The cameras, in the robot config's order."""
        return self.robot.camera_names

    def _live(self) -> _Bridge:
        if self._bridge is None:
            raise BridgeError("the ROS 1 backend is closed")
        return self._bridge

    def observe(self, with_images: bool = False) -> Observation:
        """The latest messages; decoded images only when ``with_images``."""
        header, payload = self._live().request({"op": "observe", "images": with_images})
        return observation_from_frame(header, payload, self.camera_names)

    def command(self, v_mps: float, omega_radps: float) -> None:
        """Publish one velocity command."""
        self._live().request({"op": "command", "v_mps": v_mps, "omega_radps": omega_radps})

    def close(self) -> None:
        """Send a stop and shut the bridge down; safe to call twice."""
        if self._bridge is not None:
            try:
                self._bridge.request({"op": "command", "v_mps": 0.0, "omega_radps": 0.0})
            finally:
                self._bridge.close()
                self._bridge = None

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def serve_sim_over_ros1(
    backend: SimBackend,
    master_uri: str,
    duration_s: float,
    *,
    python: Path = SYSTEM_PYTHON,
    jpeg_quality: int = 90,
    command_timeout_s: float = 0.5,
    stop: threading.Event | None = None,
) -> int:
    """Run the simulator as a ROS 1 robot in real time for ``duration_s``; returns the ticks.

    Each control period it publishes GPS, IMU, odometry and the three JPEG images with the
    simulated time as their stamps, then drives one period with the latest ``cmd_vel`` (zero
    when none arrived within ``command_timeout_s`` of wall time).
    """
    robot = backend.robot
    bridge = _Bridge("sim", bridge_config(robot, INTERVENTION_TOPIC), master_uri, python, 30.0)
    period_s = 1.0 / robot.control_hz
    ticks = 0
    started = time.monotonic()
    try:
        while time.monotonic() - started < duration_s and not (stop and stop.is_set()):
            tick = time.monotonic()
            obs = backend.observe(with_images=True)
            blobs = [encode_jpeg(obs.images[name], jpeg_quality) for name in robot.camera_names]
            assert obs.gps is not None and obs.imu_orientation_xyzw is not None
            wall_ns = time.time_ns()
            header, _ = bridge.request(
                {
                    "op": "publish",
                    "stamp_ns": wall_ns,
                    "gps": [obs.gps.lat_deg, obs.gps.lon_deg, obs.gps.alt_m],
                    "imu_xyzw": obs.imu_orientation_xyzw.tolist(),
                    "v_mps": obs.v_mps,
                    "omega_radps": obs.omega_radps,
                    "images": [
                        [name, "jpeg", len(blob)]
                        for name, blob in zip(robot.camera_names, blobs, strict=True)
                    ],
                },
                b"".join(blobs),
            )
            cmd_ns = int(_number(header.get("cmd_stamp_ns", -1)))
            is_fresh = cmd_ns > 0 and (time.time_ns() - cmd_ns) * 1e-9 < command_timeout_s
            v = _number(header.get("v_mps", 0.0)) if is_fresh else 0.0
            omega = _number(header.get("omega_radps", 0.0)) if is_fresh else 0.0
            backend.command(v, omega)
            ticks += 1
            time.sleep(max(0.0, period_s - (time.monotonic() - tick)))
    finally:
        bridge.close()
    return ticks
