"""``topomap explore --ros1`` / ``--ros2``: frontier exploration with a ROS robot, in real time.

:func:`run_ros1` and :func:`run_ros2` load Trav_θ and π_θ, open
:class:`~robot.backends.ros1.Ros1Backend` or :class:`~robot.backends.ros2.Ros2Backend` on the
robot config's topics and hand both to :func:`explore_robot`, which runs any open robot
backend (recorded and shown live when asked) into the store and writes the report: without
ground truth every cell of the zone counts as reachable, so the coverage is a lower bound.
:mod:`robot.explore_cli` dispatches ``--ros1`` and ``--ros2`` here. rclpy, rospy, torch and the
store are imported inside the functions.
"""

from __future__ import annotations

import json
from contextlib import ExitStack
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from robot.explore_run import (
    ExploreTuning,
    PlanThreshold,
    RecordTarget,
    explorer_config,
    jsonable,
    plan_threshold_of,
    recording_path,
    report_models,
    start_live_view,
    warn_if_unfit,
    wrap_recorder,
)
from topomap.planning.heuristic import Selection

if TYPE_CHECKING:
    from robot.backends.base import RobotBackend
    from robot.explorer import EdgeScorer, GoalController, RunResult
    from robot.live_view import LiveViewConfig
    from robot.report import RunReport
    from topomap.geometry.geodesy import GeoOrigin
    from topomap.robot_config import RobotConfig


@dataclass(frozen=True, slots=True)
class RobotRun:
    """A finished exploration run of a robot."""

    result: RunResult
    report: RunReport
    recording: Path | None = None
    """The run's MCAP recording, if one was written."""


def load_learned(
    robot: RobotConfig, trav: Path, bc: Path, backbone_weights: Path | None = None
) -> tuple[EdgeScorer, GoalController]:
    """Trav_θ and π_θ from their checkpoint folders, as the explorer's scorer and controller."""
    from models.policy.controller import BCController
    from models.policy.policy import load_policy
    from models.trav.predict import TravPredictor
    from robot.backends.learned import BCGoalController, TravEdgeScorer

    cameras = tuple(c.model() for c in robot.cameras)
    scorer = TravEdgeScorer(
        TravPredictor.from_checkpoint(trav, backbone_weights=backbone_weights),
        cameras,
        f"trav:{trav.name}",
    )
    warn_if_unfit(trav)
    controller = BCGoalController(BCController(load_policy(bc, backbone_weights)), f"bc:{bc.name}")
    return scorer, controller


def explore_robot(
    backend: RobotBackend,
    robot: RobotConfig,
    db: str | Path,
    out: Path,
    *,
    scorer: EdgeScorer,
    controller: GoalController,
    map_name: str,
    site: str,
    settings: dict[str, object],
    models: dict[str, str],
    selection: Selection = Selection.KINEMATIC,
    max_minutes: float = 30.0,
    goal_timeout_s: float = 30.0,
    tuning: ExploreTuning | None = None,
    threshold: float = 0.5,
    origin: GeoOrigin | None = None,
    record: RecordTarget = None,
    live: LiveViewConfig | None = None,
) -> RobotRun:
    """Explore in real time with an open robot backend; write the report, picture and config.

    Args:
        backend: The robot; the caller closes it.
        robot: Its config (cameras, d, r, λ, R, limits).
        db: The store (SQLite path or database URL) the map goes into.
        out: Folder for ``report.json``, ``map.png`` and ``config.json``.
        scorer: Trav_θ (or a stand-in).
        controller: π_θ (or a stand-in).
        map_name: The new map's name.
        site: Site name in the store.
        settings: What the caller ran with, written into ``config.json`` with the explorer's.
        models: What scored edges and drove (``{"trav": ..., "bc": ...}``), for the report.
        selection: Frontier ranking.
        max_minutes: The run ends after this much time.
        goal_timeout_s: A waypoint not reached in this time marks its edge untraversable.
        tuning: What the run changes beyond the paper's explorer (:class:`ExploreTuning`).
        threshold: The probability at or above which a predicted edge is planned on.
        origin: WGS84 anchor of the map frame (default: the first GPS fix).
        record: Where the run's MCAP goes (``"auto"``: ``MAP.mcap`` next to the store).
        live: Serve the live view of the run.
    """
    import numpy as np

    from robot.explorer import Explorer
    from robot.report import (
        Coverage,
        classify_interventions,
        make_report,
        save_map_picture,
        save_report_json,
    )
    from topomap.frontiers import GridExtent, map_grid
    from topomap.store import Store
    from topomap.store.target import parse_db

    config = explorer_config(
        robot, selection, goal_timeout_s, max_minutes, is_realtime=True, threshold=threshold,
        tuning=tuning,
    )  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    recording = recording_path(record, db, map_name)
    resolved = settings | {
        "robot_name": robot.name, "map": map_name, "site": site, "db": str(parse_db(db)),
        "selection": selection.value, "explorer": jsonable(asdict(config)),
        "record": str(recording) if recording else None,
        "live": jsonable(asdict(live)) if live else None,
    }  # fmt: skip
    (out / "config.json").write_text(json.dumps(resolved, indent=2) + "\n")
    with Store.open(db, create=True) as store, ExitStack() as stack:
        driven, state = wrap_recorder(stack, backend, robot, recording)
        explorer = Explorer(
            driven, store, robot, scorer, controller, site=site, map_name=map_name,
            origin=origin, config=config, trav_path=models.get("trav", ""),
        )  # fmt: skip
        start_live_view(stack, db, map_name, live, scorer.name, config, state, explorer)
        result = explorer.run()
        stack.close()  # the recording is complete before the report is written
        topo = store.load_map(result.map_id, model=scorer.name)
    grid = map_grid(topo, robot.frontiers, GridExtent.ZONE)
    zone = robot.frontiers.zone_cells**2
    visited = 0
    if grid is not None:
        cells = grid.cells_of(topo.positions[topo.visited_mask])
        visited = len(np.unique(cells[grid.contains(cells)], axis=0))
    coverage = Coverage(zone, visited, np.zeros((0, 2), np.int64), zone, visited)
    report = make_report(
        result, coverage, robot.frontiers, selection.value, classify_interventions(result),
        models=models,
    )  # fmt: skip
    save_report_json(report, out / "report.json")
    save_map_picture(topo, out / "map.png", result.trajectory[:, :2], robot.frontiers)
    return RobotRun(result, report, recording)


def run_ros1(
    master_uri: str,
    db: str | Path,
    out: Path,
    *,
    robot_path: Path,
    trav: Path,
    bc: Path,
    map_name: str,
    site: str,
    selection: Selection = Selection.KINEMATIC,
    max_minutes: float = 30.0,
    goal_timeout_s: float = 30.0,
    tuning: ExploreTuning | None = None,
    backbone_weights: Path | None = None,
    record: RecordTarget = None,
    live: LiveViewConfig | None = None,
    plan_threshold: PlanThreshold = 0.5,
) -> RunReport:
    """Explore with a ROS 1 robot (Trav_θ and π_θ required), in real time; write the report.

    Without ground truth every cell of the zone counts as reachable, so the coverage reported
    is a lower bound. ``record`` and ``live`` are as for :func:`robot.explore_sim.run_sim`.
    """
    from robot.backends.ros1 import Ros1Backend
    from topomap.robot_config import load_robot_config

    robot = load_robot_config(robot_path)
    threshold = plan_threshold_of(plan_threshold, trav)
    scorer, controller = load_learned(robot, trav, bc, backbone_weights)
    settings: dict[str, object] = {
        "ros1": master_uri, "robot": str(robot_path), "trav": str(trav), "bc": str(bc),
    }  # fmt: skip
    with Ros1Backend(robot, master_uri) as backend:
        run = explore_robot(
            backend, robot, db, out, scorer=scorer, controller=controller, map_name=map_name,
            site=site, settings=settings, models=report_models(trav, bc),
            selection=selection, max_minutes=max_minutes, goal_timeout_s=goal_timeout_s,
            tuning=tuning, threshold=threshold, record=record, live=live,
        )  # fmt: skip
    return run.report


def run_ros2(
    db: str | Path,
    out: Path,
    *,
    robot_path: Path,
    trav: Path,
    bc: Path,
    map_name: str,
    site: str,
    selection: Selection = Selection.KINEMATIC,
    max_minutes: float = 30.0,
    goal_timeout_s: float = 30.0,
    tuning: ExploreTuning | None = None,
    backbone_weights: Path | None = None,
    record: RecordTarget = None,
    live: LiveViewConfig | None = None,
    plan_threshold: PlanThreshold = 0.5,
    domain_id: int | None = None,
) -> RunReport:
    """Explore with a ROS 2 robot (Trav_θ and π_θ required), in real time; write the report.

    The robot is reached over rclpy on the robot config's topics (see
    :mod:`robot.backends.ros2`); ``domain_id`` None takes ``ROS_DOMAIN_ID`` (else 0). The other
    arguments are as for :func:`run_ros1`.

    Raises:
        ConfigError: a bad robot config or plan threshold.
        Ros2Error: rclpy or the message packages are not installed.
        CheckpointError: a model folder that does not load.
    """
    from robot.backends.ros2 import Ros2Backend
    from topomap.robot_config import load_robot_config

    robot = load_robot_config(robot_path)
    threshold = plan_threshold_of(plan_threshold, trav)
    scorer, controller = load_learned(robot, trav, bc, backbone_weights)
    settings: dict[str, object] = {
        "ros2": {"domain_id": domain_id}, "robot": str(robot_path), "trav": str(trav),
        "bc": str(bc),
    }  # fmt: skip
    with Ros2Backend(robot, domain_id=domain_id) as backend:
        settings["ros2"] = {"domain_id": backend.domain_id}
        run = explore_robot(
            backend, robot, db, out, scorer=scorer, controller=controller, map_name=map_name,
            site=site, settings=settings, models=report_models(trav, bc),
            selection=selection, max_minutes=max_minutes, goal_timeout_s=goal_timeout_s,
            tuning=tuning, threshold=threshold, record=record, live=live,
        )  # fmt: skip
    return run.report
