"""A small hand-built site and explorer runs over it, for the explorer tests."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from robot.backends.oracle import OracleController, OracleEdgeScorer
from robot.backends.sim import SimBackend, SimFaults
from robot.explorer import Explorer, ExplorerConfig, RunResult
from robot.sim.site import Log, Site, Tree
from topomap.config import FrontierConfig
from topomap.planning.explore import ExploreConfig
from topomap.robot_config import RobotConfig
from topomap.store import Store


def small_site() -> Site:
    """14 m x 14 m, flat, a log across the east side and two trees.

    The zone's 2 m cells have centres at even coordinates; the obstacles lie on cell borders, so
    every cell centre is on open ground.
    """
    return dataclasses.replace(
        Site.flat(14.0, 14.0),
        logs=(Log(9.0, 2.0, 9.0, 8.5, 0.2),),
        trees=(Tree(3.0, 11.0, 0.25, 8.0), Tree(9.0, 11.0, 0.2, 8.0)),
        name="small",
    )


def small_robot(robot: RobotConfig, zone_cells: int = 6) -> RobotConfig:
    return dataclasses.replace(
        robot, frontiers=FrontierConfig(cell_size_m=2.0, zone_cells=zone_cells)
    )


def explore_small(
    robot: RobotConfig,
    db: Path,
    *,
    name: str = "small-run",
    goal_timeout_s: float = 30.0,
    max_duration_s: float = 900.0,
    faults: SimFaults | None = None,
    has_second_tries: bool = True,
) -> tuple[RunResult, SimBackend]:
    site = small_site()
    robot = small_robot(robot)
    config = ExplorerConfig(
        explore=ExploreConfig(goal_timeout_s=goal_timeout_s, has_second_tries=has_second_tries),
        max_duration_s=max_duration_s,
    )
    with (
        SimBackend(site, robot, seed=0, faults=faults) as backend,
        Store.open(db, create=True) as store,
    ):
        cameras = tuple(c.model() for c in robot.cameras)
        explorer = Explorer(
            backend,
            store,
            robot,
            OracleEdgeScorer(site, backend.truth, cameras, site.origin),
            OracleController(site, backend.truth, site.origin),
            site=site.name,
            map_name=name,
            origin=site.origin,
            config=config,
        )
        return explorer.run(), backend


@dataclass(frozen=True)
class SmallRun:
    result: RunResult
    backend: SimBackend
    db: Path
    robot: RobotConfig
