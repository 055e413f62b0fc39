"""Fixtures for the robot tests: headless MuJoCo rendering, the simulated Husky, a ROS 2 domain."""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from robot.backends.ros2 import Ros2Error, require_rclpy
from topomap.robot_config import RobotConfig, load_robot_config

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session", autouse=True)
def _headless_gl() -> None:
    # MuJoCo picks its GL backend when first imported; robot.sim imports it lazily, after this.
    os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def sim_robot() -> RobotConfig:
    return load_robot_config(REPO / "data" / "robots" / "sim-husky.yaml")


def require_ros2() -> None:
    """Skip without rclpy (the ``ros2`` extra), except under CI=true, where it is a failure."""
    try:
        require_rclpy()
    except Ros2Error as err:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI=true and ROS 2 is unusable: {err}")
        pytest.skip(str(err))


def _claim_domain(stack: contextlib.ExitStack) -> int:
    """The first ROS 2 domain in 1..100 whose lock no other process holds; held by ``stack``."""
    for domain in range(1, 101):
        lock = (Path(tempfile.gettempdir()) / f"topomap-ros2-domain-{domain}.lock").open("a")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.close()
            continue
        stack.enter_context(lock)
        return domain
    pytest.fail("every ROS 2 domain in 1..100 is held by another test run on this machine")


@pytest.fixture(scope="module")
def ros2_domain() -> Iterator[int]:
    """A ROS 2 domain of this test module's own, with discovery kept on this machine.

    Sets ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (nothing multicast on the
    network) and RMW_IMPLEMENTATION=rmw_fastrtps_cpp for the module and the processes it starts.
    The domain id is held by a lock file, so test runs side by side on one machine never share
    one.
    """
    require_ros2()
    with contextlib.ExitStack() as stack:
        domain = _claim_domain(stack)
        patch = stack.enter_context(pytest.MonkeyPatch.context())
        patch.setenv("ROS_DOMAIN_ID", str(domain))
        patch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        patch.setenv("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
        yield domain
