from __future__ import annotations

import math

import numpy as np
import pytest

from topomap.planning.heuristic import (
    Selection,
    euclidean_distances_m,
    kinematic_times_s,
    selection_costs,
    turn_angles_rad,
)


def test_turn_then_drive_time_on_hand_cases() -> None:
    targets = np.array([[2.0, 0.0], [0.0, 2.0], [-2.0, 0.0]])
    times = kinematic_times_s(np.zeros(2), 0.0, targets, max_speed_mps=1.0, max_turn_radps=0.5)
    # Ahead: 2 m at 1 m/s. Left: a quarter turn at 0.5 rad/s, then 2 m. Behind: half a turn.
    assert times == pytest.approx([2.0, math.pi / 2 / 0.5 + 2.0, math.pi / 0.5 + 2.0])


def test_turn_takes_the_short_way_round() -> None:
    turns = turn_angles_rad(np.zeros(2), math.radians(170), np.array([[1.0, -0.2]]))
    # 170 deg to -11.3 deg: 181.3 deg anticlockwise, so 178.7 deg clockwise.
    assert turns[0] == pytest.approx(2 * math.pi - math.radians(170) - math.atan2(0.2, 1.0))
    assert turns[0] <= math.pi


def test_kinematic_prefers_ahead_where_euclidean_prefers_nearer_behind() -> None:
    targets = np.array([[-1.5, 0.0], [2.5, 0.0]])
    kin = selection_costs(Selection.KINEMATIC, np.zeros(2), 0.0, targets, 1.0, 1.0)
    euc = selection_costs(Selection.EUCLIDEAN, np.zeros(2), 0.0, targets, 1.0, 1.0)
    assert int(np.argmin(kin)) == 1
    assert int(np.argmin(euc)) == 0
    assert euc == pytest.approx(euclidean_distances_m(np.zeros(2), targets))


def test_limits_must_be_positive() -> None:
    with pytest.raises(ValueError, match="max_turn_radps=0"):
        kinematic_times_s(np.zeros(2), 0.0, np.ones((1, 2)), 1.0, 0.0)
