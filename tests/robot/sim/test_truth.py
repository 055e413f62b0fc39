from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from robot.sim.site import Brush, Log, Site, Water
from robot.sim.truth import FootprintConfig, Hazard, compute_truth, has_safe_path
from topomap.errors import ConfigError

SOUTH = np.array([5.0, 2.0])
NORTH = np.array([5.0, 10.0])


def corridor() -> Site:
    """A flat 10 m x 12 m site; tests put obstacles across y = 6 between SOUTH and NORTH."""
    return Site.flat(10.0, 12.0)


def test_empty_site_is_traversable() -> None:
    truth = compute_truth(corridor())
    assert truth.traversable.all()
    assert has_safe_path(truth, SOUTH, NORTH)


def test_log_across_the_path_is_untraversable() -> None:
    site = dataclasses.replace(corridor(), logs=(Log(0.0, 6.0, 10.0, 6.0, 0.2),))
    truth = compute_truth(site)
    assert truth.hazard_at(np.array([[3.0, 6.0]]))[0] == Hazard.OBSTACLE
    assert not truth.is_traversable(np.array([[3.0, 6.3]]))[0]
    assert not has_safe_path(truth, SOUTH, NORTH)


def test_gap_around_the_log_is_traversable() -> None:
    site = dataclasses.replace(corridor(), logs=(Log(0.0, 6.0, 8.0, 6.0, 0.2),))
    truth = compute_truth(site)
    assert truth.is_traversable(np.array([[9.3, 6.0]]))[0]
    assert has_safe_path(truth, SOUTH, NORTH)


@pytest.mark.parametrize(("gap_m", "expected"), [(0.6, False), (1.2, True)])
def test_gap_between_logs_must_fit_the_robot(gap_m: float, expected: bool) -> None:
    r = 0.2
    left = Log(0.0, 6.0, 5.0 - gap_m / 2 - r, 6.0, r)
    right = Log(5.0 + gap_m / 2 + r, 6.0, 10.0, 6.0, r)
    truth = compute_truth(dataclasses.replace(corridor(), logs=(left, right)))
    assert has_safe_path(truth, SOUTH, NORTH) is expected


def test_water_is_untraversable() -> None:
    stream = tuple(Water(float(x), 6.0, 0.6, -0.05) for x in np.arange(0.0, 10.5, 0.5))
    truth = compute_truth(dataclasses.replace(corridor(), water=stream))
    assert truth.hazard_at(np.array([[4.0, 6.0]]))[0] == Hazard.WATER
    assert not has_safe_path(truth, SOUTH, NORTH)
    pond = compute_truth(dataclasses.replace(corridor(), water=(Water(5.0, 6.0, 1.5, -0.05),)))
    assert not pond.is_traversable(np.array([[5.0, 6.0]]))[0]
    assert has_safe_path(pond, SOUTH, NORTH)


def _ridge(slope_deg: float) -> Site:
    """A 1 m high ridge across the corridor at y = 6 with flanks of ``slope_deg``."""
    site = corridor()
    _, gy = site.grid_xy()
    run_m = 1.0 / np.tan(np.radians(slope_deg))
    heights = np.clip(1.0 - np.abs(gy - 6.0) / run_m, 0.0, None)
    return dataclasses.replace(site, heights_m=heights)


def test_steep_slope_is_untraversable() -> None:
    truth = compute_truth(_ridge(35.0))
    assert truth.hazard_at(np.array([[5.0, 5.7]]))[0] == Hazard.SLOPE
    assert not has_safe_path(truth, SOUTH, NORTH)


def test_gentle_slope_is_traversable() -> None:
    truth = compute_truth(_ridge(10.0))
    assert (truth.hazard == Hazard.NONE).all()
    assert has_safe_path(truth, SOUTH, NORTH)


def test_brush_is_drivable() -> None:
    bushes = tuple(Brush(float(x), 6.0, 0.8, 0.5) for x in range(11))
    truth = compute_truth(dataclasses.replace(corridor(), brush=bushes))
    assert has_safe_path(truth, SOUTH, NORTH)


def test_path_must_stay_inside_the_allowed_region() -> None:
    site = dataclasses.replace(corridor(), logs=(Log(0.0, 6.0, 8.0, 6.0, 0.2),))
    truth = compute_truth(site)
    gx, _ = site.grid_xy()
    west = gx < 7.0  # the gap at x > 8.4 is outside
    assert not has_safe_path(truth, SOUTH, NORTH, allowed=west)
    assert has_safe_path(truth, SOUTH, NORTH, allowed=gx > 4.0)


def test_footprint_config_rejects_bad_values() -> None:
    with pytest.raises(ConfigError, match=r"FootprintConfig.width_m=0"):
        FootprintConfig(width_m=0)
    assert FootprintConfig().clearance_m == pytest.approx(0.335 + 0.08)
