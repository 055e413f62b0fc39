"""The ROS 1 side of the ROS 1 bridge: a rospy node run by Debian's ``/usr/bin/python3``.

rospy exists only for the system Python, while the explorer runs in the project's venv (numpy,
torch, MuJoCo). So :class:`robot.backends.ros1.Ros1Backend` starts this file as a child process
and talks to it over its stdin/stdout. It imports the standard library, rospy and the message
packages only; images are forwarded as the compressed bytes they arrived in.

Protocol (one request per line on stdin, JSON; each reply is a frame on stdout: a 4-byte
big-endian header length, the JSON header, then the binary payloads the header lists):

``robot`` mode (the explorer's side: subscribe to sensors, publish ``cmd_vel``)
    ``{"op": "observe", "images": bool}`` -> header ``{"stamp_ns", "gps": {stamp_ns, lat_deg,
    lon_deg, alt_m} | null, "imu": {stamp_ns, xyzw} | null, "v_mps", "omega_radps",
    "image_stamps_ns": {camera: ns}, "images": [[camera, format, nbytes], ...],
    "interventions": [[stamp_ns, cause], ...]}`` + image bytes in that order.
    ``{"op": "command", "v_mps": float, "omega_radps": float}`` -> header ``{"ok": true}``.
``sim`` mode (a simulator's side: publish sensors, subscribe to ``cmd_vel``)
    ``{"op": "publish", "stamp_ns", "gps": [lat, lon, alt], "imu_xyzw": [4], "v_mps",
    "omega_radps", "images": [[camera, format, nbytes], ...]}`` followed on stdin by the image
    bytes -> header ``{"v_mps", "omega_radps", "cmd_stamp_ns"}``: the latest ``cmd_vel``.
Both: ``{"op": "close"}`` -> header ``{"ok": true}``, then the node exits.

The first frame, before any request, is ``{"ready": true}`` once the node is registered.
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import threading
from collections.abc import Sequence

import rospy

# Debian's ROS 1 message packages (untyped: pyproject's mypy overrides name them).
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from sensor_msgs.msg import (
    CompressedImage,
    Imu,
    NavSatFix,
)
from std_msgs.msg import String


def _ns(stamp: object) -> int:
    return int(stamp.to_nsec())  # type: ignore[attr-defined]


def _send(header: dict[str, object], payloads: Sequence[bytes] = ()) -> None:
    data = json.dumps(header).encode()
    out = sys.stdout.buffer
    out.write(struct.pack(">I", len(data)))
    out.write(data)
    for payload in payloads:
        out.write(payload)
    out.flush()


class RobotSide:
    """Subscribes to the robot's sensors and publishes velocity commands."""

    def __init__(self, config: dict[str, object]) -> None:
        self.lock = threading.Lock()
        self.gps: dict[str, object] | None = None
        self.imu: dict[str, object] | None = None
        self.v = 0.0
        self.omega = 0.0
        self.images: dict[str, tuple[int, str, bytes]] = {}
        self.interventions: list[list[object]] = []
        topics = config["topics"]
        assert isinstance(topics, dict)
        cameras = config["cameras"]
        assert isinstance(cameras, dict)
        rospy.Subscriber(topics["gps"], NavSatFix, self._on_gps, queue_size=5)
        rospy.Subscriber(topics["imu"], Imu, self._on_imu, queue_size=5)
        if topics.get("odom"):
            rospy.Subscriber(topics["odom"], Odometry, self._on_odom, queue_size=5)
        for name, topic in cameras.items():
            rospy.Subscriber(
                topic,
                CompressedImage,
                self._on_image,
                callback_args=name,
                queue_size=2,
                buff_size=1 << 22,
            )
        rospy.Subscriber(config["intervention_topic"], String, self._on_intervention, queue_size=10)
        self.cmd = rospy.Publisher(topics["cmd"], Twist, queue_size=1)

    def _on_gps(self, msg: object) -> None:
        with self.lock:
            self.gps = {
                "stamp_ns": _ns(msg.header.stamp),  # type: ignore[attr-defined]
                "lat_deg": msg.latitude,  # type: ignore[attr-defined]
                "lon_deg": msg.longitude,  # type: ignore[attr-defined]
                "alt_m": msg.altitude,  # type: ignore[attr-defined]
            }

    def _on_imu(self, msg: object) -> None:
        q = msg.orientation  # type: ignore[attr-defined]
        with self.lock:
            self.imu = {"stamp_ns": _ns(msg.header.stamp), "xyzw": [q.x, q.y, q.z, q.w]}  # type: ignore[attr-defined]

    def _on_odom(self, msg: object) -> None:
        twist = msg.twist.twist  # type: ignore[attr-defined]
        with self.lock:
            self.v = float(twist.linear.x)
            self.omega = float(twist.angular.z)

    def _on_image(self, msg: object, name: str) -> None:
        with self.lock:
            self.images[name] = (_ns(msg.header.stamp), str(msg.format), bytes(msg.data))  # type: ignore[attr-defined]

    def _on_intervention(self, msg: object) -> None:
        with self.lock:
            self.interventions.append([rospy.Time.now().to_nsec(), str(msg.data)])  # type: ignore[attr-defined]

    def handle(self, request: dict[str, object]) -> None:
        """Answer one ``observe`` or ``command`` request."""
        if request["op"] == "observe":
            with self.lock:
                header: dict[str, object] = {
                    "stamp_ns": rospy.Time.now().to_nsec(),
                    "gps": self.gps,
                    "imu": self.imu,
                    "v_mps": self.v,
                    "omega_radps": self.omega,
                    "image_stamps_ns": {name: image[0] for name, image in self.images.items()},
                    "interventions": self.interventions,
                }
                self.interventions = []
                chosen = list(self.images.items()) if request.get("images") else []
            header["images"] = [[name, image[1], len(image[2])] for name, image in chosen]
            _send(header, [image[2] for _, image in chosen])
        elif request["op"] == "command":
            twist = Twist()
            twist.linear.x = float(request["v_mps"])  # type: ignore[arg-type]
            twist.angular.z = float(request["omega_radps"])  # type: ignore[arg-type]
            self.cmd.publish(twist)
            _send({"ok": True})
        else:
            _send({"error": f"unknown op {request['op']!r} in robot mode"})


class SimSide:
    """Publishes a simulator's sensors and reports the latest velocity command."""

    def __init__(self, config: dict[str, object]) -> None:
        self.lock = threading.Lock()
        self.cmd = [0.0, 0.0, -1]
        topics = config["topics"]
        assert isinstance(topics, dict)
        cameras = config["cameras"]
        assert isinstance(cameras, dict)
        self.frame_id = str(config.get("base_frame", "base_link"))
        self.gps = rospy.Publisher(topics["gps"], NavSatFix, queue_size=5)
        self.imu = rospy.Publisher(topics["imu"], Imu, queue_size=5)
        self.odom = (
            rospy.Publisher(topics["odom"], Odometry, queue_size=5) if topics.get("odom") else None
        )
        self.cameras = {
            name: rospy.Publisher(topic, CompressedImage, queue_size=2)
            for name, topic in cameras.items()
        }
        rospy.Subscriber(topics["cmd"], Twist, self._on_cmd, queue_size=1)

    def _on_cmd(self, msg: object) -> None:
        with self.lock:
            self.cmd = [float(msg.linear.x), float(msg.angular.z), rospy.Time.now().to_nsec()]  # type: ignore[attr-defined]

    def handle(self, request: dict[str, object]) -> None:
        """Answer one ``publish`` request (its image bytes follow on stdin)."""
        if request["op"] != "publish":
            _send({"error": f"unknown op {request['op']!r} in sim mode"})
            return
        stamp = rospy.Time(nsecs=int(request["stamp_ns"]))  # type: ignore[call-overload]
        images = request.get("images") or []
        assert isinstance(images, list)
        blobs = [sys.stdin.buffer.read(int(n)) for _, _, n in images]
        gps = request["gps"]
        assert isinstance(gps, list)
        fix = NavSatFix()
        fix.header.stamp = stamp
        fix.header.frame_id = "gps"
        fix.latitude, fix.longitude, fix.altitude = (float(x) for x in gps)
        self.gps.publish(fix)
        imu = Imu()
        imu.header.stamp = stamp
        imu.header.frame_id = self.frame_id
        q = request["imu_xyzw"]
        imu.orientation.x, imu.orientation.y, imu.orientation.z, imu.orientation.w = q  # type: ignore[misc]
        self.imu.publish(imu)
        if self.odom is not None:
            odom = Odometry()
            odom.header.stamp = stamp
            odom.twist.twist.linear.x = float(request["v_mps"])  # type: ignore[arg-type]
            odom.twist.twist.angular.z = float(request["omega_radps"])  # type: ignore[arg-type]
            self.odom.publish(odom)
        for (name, fmt, _), blob in zip(images, blobs, strict=True):
            msg = CompressedImage()
            msg.header.stamp = stamp
            msg.header.frame_id = name
            msg.format = fmt
            msg.data = blob
            self.cameras[name].publish(msg)
        with self.lock:
            v, omega, cmd_ns = self.cmd
        _send({"v_mps": v, "omega_radps": omega, "cmd_stamp_ns": cmd_ns})


def main() -> None:
    """Run the bridge node until ``close`` or the end of stdin."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", choices=["robot", "sim"])
    parser.add_argument("config", help="JSON: topics, cameras (name -> topic), intervention_topic")
    parser.add_argument("--name", default="topomap_bridge")
    args = parser.parse_args()
    config = json.loads(args.config)
    rospy.init_node(args.name, anonymous=True, disable_signals=True)
    side = RobotSide(config) if args.mode == "robot" else SimSide(config)
    _send({"ready": True})
    for line in sys.stdin.buffer:
        if not line.strip():
            continue
        request = json.loads(line)
        if request.get("op") == "close":
            _send({"ok": True})
            break
        side.handle(request)
    rospy.signal_shutdown("closed by the parent")


if __name__ == "__main__":
    main()
