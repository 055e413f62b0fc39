"""The oracle controller stand-in: it keeps the whole chassis, not only its centre, off hazards."""

from __future__ import annotations

import dataclasses

import numpy as np

from robot.backends.base import Observation
from robot.backends.oracle import OracleController
from robot.sim.site import Site, Tree
from robot.sim.truth import compute_truth
from topomap.geometry.frames import quaternion_from_yaw, transform_from_pose


def _action(
    site: Site, xy: tuple[float, float], yaw: float, goal: tuple[float, float]
) -> tuple[float, float]:
    controller = OracleController(site, compute_truth(site), site.origin)
    observation = Observation(
        stamp_ns=0, gps=None, imu_orientation_xyzw=None, imu_stamp_ns=-1, v_mps=0.0,
        omega_radps=0.0, image_stamps_ns={},
    )  # fmt: skip
    pose = transform_from_pose(np.array([xy[0], xy[1], 0.0]), quaternion_from_yaw(yaw))
    return controller.select_action(observation, pose, np.array([goal[0], goal[1], 0.0]))


def test_it_drives_on_where_the_chassis_is_clear() -> None:
    v, _ = _action(Site.flat(8.0, 8.0), (3.0, 4.0), 0.0, (6.0, 4.6))
    assert v > 0.2


def test_it_turns_before_its_front_meets_a_trunk_its_centre_clears() -> None:
    # A trunk 0.6 m ahead and 0.3 m to the left: the centre's route to the goal passes it on
    # the right with the half width the truth keeps, but the front edge would hit it.
    trunk = Tree(3.6, 4.3, 0.15, 8.0)
    site = dataclasses.replace(Site.flat(8.0, 8.0), trees=(trunk,))
    truth = compute_truth(site)
    rc = truth.cell_of(np.array([[3.0, 4.0]]))[0]
    assert truth.traversable[rc[0], rc[1]]  # the centre may be here
    v, omega = _action(site, (3.0, 4.0), 0.0, (6.0, 4.4))
    assert v == 0.0 and omega != 0.0
