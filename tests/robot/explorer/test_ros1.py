"""The ROS 1 backend against a real roscore, with the simulator publishing over ROS."""

from __future__ import annotations

import math
import os
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from polling import wait_for

from robot.backends.oracle import OracleController, OracleEdgeScorer
from robot.backends.recording import RecordingBackend
from robot.backends.ros1 import INTERVENTION_TOPIC, SYSTEM_PYTHON, Ros1Backend
from robot.explorer import Explorer, ExplorerConfig
from robot.sim.site import Site
from robot.sim.truth import compute_truth
from topomap.geometry.geodesy import LocalFrame
from topomap.ingest import Recording
from topomap.robot_config import RobotConfig
from topomap.store import Store

REPO = Path(__file__).resolve().parents[3]


def _ros1_missing() -> str | None:
    if shutil.which("roscore") is None:
        return "roscore not found (apt-get install ros-core python3-rospy python3-sensor-msgs ...)"
    if not SYSTEM_PYTHON.exists():
        return f"{SYSTEM_PYTHON} not found"
    probe = subprocess.run(
        [
            str(SYSTEM_PYTHON),
            "-c",
            "import rospy, sensor_msgs.msg, nav_msgs.msg, geometry_msgs.msg",
        ],
        capture_output=True,
        check=False,
    )
    if probe.returncode:
        return f"rospy or the message packages do not import in {SYSTEM_PYTHON}"
    return None


MISSING = _ros1_missing()
pytestmark = pytest.mark.skipif(MISSING is not None, reason=f"ROS 1 unavailable: {MISSING}")


@pytest.fixture
def master(tmp_path: Path) -> Iterator[str]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    uri = f"http://127.0.0.1:{port}"
    env = dict(os.environ, ROS_MASTER_URI=uri, ROS_HOME=str(tmp_path / "ros"))
    core = subprocess.Popen(
        ["roscore", "-p", str(port)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )

    def is_up() -> bool:
        with socket.socket() as s:
            return s.connect_ex(("127.0.0.1", port)) == 0

    try:
        wait_for(is_up, 30.0, "roscore")
        yield uri
    finally:
        core.terminate()
        core.wait(timeout=20)


_SIM_SERVER = """
import sys
from pathlib import Path
from robot.backends.ros1 import serve_sim_over_ros1
from robot.backends.sim import SimBackend
from robot.sim.site import Site
from topomap.robot_config import load_robot_config
robot = load_robot_config(Path(sys.argv[1]))
with SimBackend(Site.flat(12.0, 12.0), robot, seed=0) as backend:
    serve_sim_over_ros1(backend, sys.argv[2], float(sys.argv[3]))
"""


@pytest.fixture
def sim_over_ros(master: str) -> Iterator[str]:
    env = dict(os.environ, PYTHONPATH=str(REPO), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    server = subprocess.Popen(
        [sys.executable, "-c", _SIM_SERVER, str(REPO / "data/robots/sim-husky.yaml"), master, "90"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        yield master
    finally:
        server.kill()
        server.wait()


def test_round_trip_sensors_commands_and_interventions(
    sim_robot: RobotConfig, sim_over_ros: str
) -> None:
    frame = LocalFrame(Site.flat(12.0, 12.0).origin)
    with Ros1Backend(sim_robot, sim_over_ros) as backend:
        first = wait_for(
            lambda: (
                (o := backend.observe(with_images=True)).gps is not None
                and len(o.images) == 3
                and o
            ),
            30.0,
            "GPS and three images over ROS",
        )
        assert {name: image.shape for name, image in first.images.items()} == dict.fromkeys(
            sim_robot.camera_names, (224, 224, 3)
        )
        assert first.imu_orientation_xyzw is not None
        start = frame.to_enu(first.gps.lat_deg, first.gps.lon_deg, first.gps.alt_m)
        # The robot starts at the site's centre facing east; drive east for about 2 s.
        for _ in range(10):
            backend.command(0.5, 0.0)
            time.sleep(0.2)
        backend.command(0.0, 0.0)
        later = wait_for(
            lambda: (
                (o := backend.observe()).gps is not None
                and o.gps.stamp_ns > first.gps.stamp_ns + 2_000_000_000
                and o
            ),
            10.0,
            "a newer GPS fix",
        )
        moved = frame.to_enu(later.gps.lat_deg, later.gps.lon_deg, later.gps.alt_m) - start
        assert moved[0] > 0.4 and abs(moved[1]) < 0.2
        assert later.v_mps >= 0.0
        subprocess.run(
            ["rostopic", "pub", "-1", INTERVENTION_TOPIC, "std_msgs/String", "data: 'e-stop'"],
            env=dict(os.environ, ROS_MASTER_URI=sim_over_ros),
            check=True,
            capture_output=True,
            timeout=30,
        )
        seen = wait_for(lambda: backend.observe().interventions, 10.0, "the intervention message")
        assert [i.cause for i in seen] == ["e-stop"]


def test_explorer_drives_over_ros1_and_stores_nodes(
    sim_robot: RobotConfig, sim_over_ros: str, tmp_path: Path
) -> None:
    site = Site.flat(12.0, 12.0)
    truth = compute_truth(site)
    cameras = tuple(c.model() for c in sim_robot.cameras)
    config = ExplorerConfig(max_duration_s=20.0, is_realtime=True)
    mcap = tmp_path / "over-ros1.mcap"
    with (
        Ros1Backend(sim_robot, sim_over_ros) as ros,
        RecordingBackend(ros, sim_robot, mcap) as backend,
        Store.open(tmp_path / "ros.sqlite", create=True) as store,
    ):
        explorer = Explorer(
            backend,
            store,
            sim_robot,
            OracleEdgeScorer(site, truth, cameras, site.origin),
            OracleController(site, truth, site.origin),
            site=site.name,
            map_name="over-ros1",
            origin=site.origin,
            config=config,
        )
        result = explorer.run()
        built = store.load_built(result.map_id)
    assert built is not None
    # The loop never ran faster than the control rate (slow ticks, e.g. scoring a node, may
    # make it slower).
    assert len(result.trajectory) <= 1.1 * result.duration_s * sim_robot.control_hz + 2
    assert result.nodes >= 3
    assert result.distance_m > 2.0
    # Only start-up stops (before the first messages arrived) are allowed.
    assert all("yet" in stop.reason for stop in result.stops)
    assert math.isfinite(float(np.abs(result.trajectory[:, :2]).max()))
    # The run over ROS is recorded like a simulated one: a frame per camera per node, and a
    # command and a fix per tick.
    with Recording.open(mcap) as recording:
        topics = recording.topics
    for spec in sim_robot.cameras:
        assert topics[spec.topic].count == result.nodes, spec.name
    assert sim_robot.topics.cmd is not None and sim_robot.topics.gps is not None
    ticks = len(result.trajectory)
    assert topics[sim_robot.topics.cmd].count >= ticks - len(result.stops)
    assert topics[sim_robot.topics.gps].count >= ticks - len(result.stops)
