"""The oracle's score from the robot's own view (the look-again check), on a hand-built site."""

from __future__ import annotations

import dataclasses

import numpy as np

from robot.backends.base import Observation
from robot.backends.oracle import OracleEdgeScorer
from robot.sim.husky import pose_on_terrain
from robot.sim.site import Log, Site
from robot.sim.truth import compute_truth
from topomap.robot_config import RobotConfig


def test_the_oracle_view_sees_the_log_ahead_and_open_ground(sim_robot: RobotConfig) -> None:
    # A log across the whole site along x = 9: no way around it.
    site = dataclasses.replace(Site.flat(14.0, 14.0), logs=(Log(9.0, 0.2, 9.0, 13.8, 0.2),))
    cameras = tuple(c.model() for c in sim_robot.cameras)
    scorer = OracleEdgeScorer(site, compute_truth(site), cameras, site.origin)
    assert not scorer.view_needs_images
    T = pose_on_terrain(site, 4.0, 5.0, 0.0)  # at (4, 5) facing east
    blind = Observation(0, None, None, -1, 0.0, 0.0, {})

    # Open ground ahead; beyond the log; above the robot, where no camera sees.
    goals = np.array([[6.5, 5.0, 0.0], [10.5, 5.0, 0.0], [4.0, 5.0, 6.0]])
    assert scorer.score_view(blind, T, goals, np.zeros(3, dtype=bool)) == [1.0, 0.0, None]
