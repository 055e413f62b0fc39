"""``topomap explore``: frontier exploration in the simulator (or on a ROS robot), with a report.

The lead registers :func:`explore` in the ``topomap.commands`` entry-point group as ``explore``.
The simulator, MuJoCo and the store are imported inside the functions, so ``topomap --help``
stays fast.
"""

from __future__ import annotations

import json
import logging
import math
import os
from contextlib import ExitStack
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from topomap.planning.heuristic import Selection
from topomap.resources import data_file

if TYPE_CHECKING:
    from collections.abc import Callable

    from models.shipped import ModelKind
    from robot.backends.base import RobotBackend
    from robot.backends.recording import RobotState
    from robot.explorer import EdgeScorer, Explorer, ExplorerConfig, GoalController, RunResult
    from robot.live_view import LiveViewConfig
    from robot.report import RunReport
    from topomap.robot_config import RobotConfig

logger = logging.getLogger(__name__)

SIM_ROBOT = data_file("robots", "sim-husky.yaml")

SelectionName = Literal["kinematic", "euclidean"]

PlanThreshold = float | Literal["model"]
"""The edge probability the explorer plans on: a number, or the Trav_θ's validation threshold."""

RecordTarget = Path | Literal["auto"] | None
"""Where a run's MCAP goes: a path, ``"auto"`` (``MAP.mcap`` next to the store) or nowhere."""


@dataclass(frozen=True, slots=True)
class SimRun:
    """A finished simulated exploration run."""

    result: RunResult
    report: RunReport
    recording: Path | None = None
    """The run's MCAP recording, if one was written."""


def explorer_config(
    robot: RobotConfig,
    selection: Selection,
    goal_timeout_s: float,
    max_minutes: float,
    *,
    is_realtime: bool,
    threshold: float = 0.5,
) -> ExplorerConfig:
    """The explorer's settings for ``robot``: frontier costs at its speed and turn-rate limits.

    ``threshold`` is the probability at or above which a predicted edge is planned on.
    """
    from robot.explorer import ExplorerConfig
    from topomap.planning.explore import ExploreConfig

    return ExplorerConfig(
        explore=ExploreConfig(
            selection=selection,
            max_speed_mps=robot.limits.v_max_mps,
            max_turn_radps=robot.limits.omega_max_radps,
            goal_timeout_s=goal_timeout_s,
        ),
        max_duration_s=max_minutes * 60.0,
        is_realtime=is_realtime,
        threshold=threshold,
    )


def run_sim(
    seed: int,
    db: str | Path,
    out: Path,
    *,
    size: str = "20x20",
    robot_path: Path = SIM_ROBOT,
    map_name: str | None = None,
    selection: Selection = Selection.KINEMATIC,
    max_minutes: float = 30.0,
    sensor_seed: int = 0,
    goal_timeout_s: float = 30.0,
    trav: Path | None = None,
    bc: Path | None = None,
    backbone_weights: Path | None = None,
    record: RecordTarget = None,
    live: LiveViewConfig | None = None,
    plan_threshold: PlanThreshold = 0.5,
) -> SimRun:
    """Explore simulated site ``seed`` with Trav_θ and π_θ, or their oracle stand-ins.

    ``trav`` and ``bc`` are checkpoint folders of the trained models; where one is None the
    simulator's ground-truth oracle takes its place (an upper bound, reported as such).

    Writes into ``out``: ``report.json``, ``map.png`` and ``config.json`` (the resolved run
    settings). The map goes into the store at ``db`` node by node. With ``record`` the run is
    also recorded as MCAP (:class:`~robot.backends.recording.RecordingBackend`; ``"auto"``:
    ``MAP.mcap`` next to the store); with ``live`` a viser view shows the map as it grows.
    ``plan_threshold`` is the probability an edge needs to be planned on: a number, or
    ``"model"`` for the threshold ``trav`` was validated at (its ``stats.json``).
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    import dataclasses

    import numpy as np

    from robot.backends.oracle import OracleController, OracleEdgeScorer
    from robot.backends.sim import SimBackend
    from robot.explorer import Explorer
    from robot.report import (
        classify_interventions,
        make_report,
        save_map_picture,
        save_report_json,
        site_positions,
        truth_coverage,
    )
    from robot.sim.site import SiteConfig, generate_site, parse_size
    from topomap.config import FrontierConfig
    from topomap.model import EdgeKind
    from topomap.robot_config import load_robot_config
    from topomap.store import Store
    from topomap.store.target import parse_db

    size_x, size_y = parse_size(size)
    robot = load_robot_config(robot_path)
    cells = max(1, math.floor(min(size_x, size_y) / robot.frontiers.cell_size_m))
    frontiers = FrontierConfig(
        cell_size_m=robot.frontiers.cell_size_m,
        zone_cells=cells,
        diagonal_neighbours=robot.frontiers.diagonal_neighbours,
    )
    robot = dataclasses.replace(robot, frontiers=frontiers)
    site = generate_site(seed, SiteConfig(size_x_m=size_x, size_y_m=size_y))
    name = map_name or f"explore-{site.name}-{selection.value}"
    config = explorer_config(
        robot, selection, goal_timeout_s, max_minutes, is_realtime=False,
        threshold=plan_threshold_of(plan_threshold, trav),
    )  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    recording = _recording_path(record, db, name)
    settings = {
        "site_seed": seed, "size": size, "robot": str(robot_path), "map": name,
        "db": str(parse_db(db)),
        "selection": selection.value, "sensor_seed": sensor_seed,
        "trav": str(trav) if trav else "oracle", "bc": str(bc) if bc else "oracle",
        "plan_threshold": config.threshold, "zone_cells": cells,
        "explorer": _jsonable(asdict(config)),
        "record": str(recording) if recording else None,
        "live": _jsonable(asdict(live)) if live else None,
    }  # fmt: skip
    (out / "config.json").write_text(json.dumps(settings, indent=2) + "\n")
    with (
        SimBackend(site, robot, sensor_seed) as backend,
        Store.open(db, create=True) as store,
        ExitStack() as stack,
    ):
        cameras = tuple(c.model() for c in robot.cameras)
        oracle = OracleEdgeScorer(site, backend.truth, cameras, site.origin)
        scorer: EdgeScorer = oracle
        controller: GoalController = OracleController(
            site, backend.truth, site.origin, robot.limits.v_max_mps, robot.limits.omega_max_radps
        )
        if trav is not None:
            from models.trav.predict import TravPredictor
            from robot.backends.learned import TravEdgeScorer

            predictor = TravPredictor.from_checkpoint(trav, backbone_weights=backbone_weights)
            scorer = TravEdgeScorer(predictor, cameras, f"trav:{trav.name}")
        if bc is not None:
            from models.policy.controller import BCController
            from models.policy.policy import load_policy
            from robot.backends.learned import BCGoalController

            policy = load_policy(bc, backbone_weights)
            controller = BCGoalController(BCController(policy), f"bc:{bc.name}")
        driven, state = _record(stack, backend, robot, recording)
        explorer = Explorer(
            driven, store, robot, scorer, controller, site=site.name, map_name=name,
            origin=site.origin, config=config, trav_path=str(trav) if trav else "oracle",
        )  # fmt: skip
        _start_live(stack, db, name, live, scorer.name, config, state, explorer)
        result = explorer.run()
        stack.close()  # the recording is complete before the report is written
        topo = store.load_map(result.map_id, model=scorer.name)
        built = store.load_built(result.map_id)
        positions = site_positions(topo, result, site)
        coverage = truth_coverage(topo, frontiers, site, backend.truth, positions)
        truth_states: dict[int, float] = {}
        if built is not None:
            edges = [r.edge for r in result.interventions if r.edge is not None]
            truth_states = oracle.score_edges(
                built, np.array(edges, dtype=np.int64), lambda _: {}
            ).edges
        driven_edges = set()
        if built is not None:
            driven_edges = set(
                np.flatnonzero(built.topo.edge_kinds == EdgeKind.DRIVEN.code).tolist()
            )
        causes = classify_interventions(
            result, lambda e: e in driven_edges or truth_states.get(e, 0.0) >= 0.5
        )
        report = make_report(
            result, coverage, frontiers, selection.value, causes,
            turned_rad=backend.turned_rad, distance_m=backend.odometer_m,
            models={"trav": str(trav) if trav else "oracle", "bc": str(bc) if bc else "oracle"},
        )  # fmt: skip
        save_report_json(report, out / "report.json")
        save_map_picture(
            topo, out / "map.png", result.trajectory[:, :2], frontiers,
            title=f"{name}: coverage {100 * report.coverage:.0f} %",
        )  # fmt: skip
    return SimRun(result, report, recording)


def plan_threshold_of(choice: PlanThreshold, trav: Path | None) -> float:
    """The probability the explorer plans at: ``choice``, or the model's validation threshold.

    Raises:
        ConfigError: ``"model"`` without a Trav_θ checkpoint, or one that records no threshold.
    """
    from topomap.errors import ConfigError

    if choice != "model":
        return float(choice)
    if trav is None:
        raise ConfigError("--plan-threshold model needs a Trav_θ checkpoint, not the oracle")
    stats = trav / "stats.json"
    value = json.loads(stats.read_text()).get("threshold") if stats.is_file() else None
    if not isinstance(value, int | float) or not 0.0 < value < 1.0:
        raise ConfigError(f"{stats}: no validation 'threshold' in (0, 1) to plan at ({value!r})")
    return float(value)


def _recording_path(record: RecordTarget, db: str | Path, map_name: str) -> Path | None:
    from robot.backends.recording import default_recording_path

    if record == "auto":
        return default_recording_path(db, map_name)
    return record if isinstance(record, Path) else None


def _record(
    stack: ExitStack, backend: RobotBackend, robot: RobotConfig, recording: Path | None
) -> tuple[RobotBackend, Callable[[], RobotState | None] | None]:
    """Wrap ``backend`` in the MCAP recorder when asked; closed by ``stack``.

    Returns:
        The backend the explorer drives, and the recorder's latest state (None without one).
    """
    from robot.backends.recording import RecordingBackend

    if recording is None:
        return backend, None
    recorder = stack.enter_context(RecordingBackend(backend, robot, recording))
    logger.info("recording the run into %s", recording)
    return recorder, recorder.latest_state


def _start_live(
    stack: ExitStack,
    db: str | Path,
    map_name: str,
    live: LiveViewConfig | None,
    model: str,
    config: ExplorerConfig,
    state: Callable[[], RobotState | None] | None,
    explorer: Explorer,
) -> None:
    """Serve the live view of the run when asked; stopped by ``stack``."""
    if live is None:
        return
    import dataclasses

    from robot.live_view import LiveView

    live = dataclasses.replace(live, threshold=config.threshold)  # draw as the run plans
    view = LiveView(
        db, map_name, config=live, model=model, robot_state=state, plan=explorer.current_plan
    )
    stack.enter_context(view)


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
    backbone_weights: Path | None = None,
    record: RecordTarget = None,
    live: LiveViewConfig | None = None,
    plan_threshold: PlanThreshold = 0.5,
) -> RunReport:
    """Explore with a ROS 1 robot (Trav_θ and π_θ required), in real time; write the report.

    Without ground truth every cell of the zone counts as reachable, so the coverage reported
    is a lower bound. ``record`` and ``live`` are as for :func:`run_sim`.
    """
    from robot.backends.ros1 import Ros1Backend
    from robot.explore_ros import explore_robot, load_learned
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
            site=site, settings=settings, models={"trav": str(trav), "bc": str(bc)},
            selection=selection, max_minutes=max_minutes, goal_timeout_s=goal_timeout_s,
            threshold=threshold, record=record, live=live,
        )  # fmt: skip
    return run.report


def _parse_threshold(text: str) -> PlanThreshold:
    from topomap.errors import ConfigError

    if text == "model":
        return "model"
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0.0 < value < 1.0:
        raise ConfigError(f"--plan-threshold {text}: give a probability in (0, 1) or 'model'")
    return value


def _sim_model(spec: str | None, kind: ModelKind) -> Path | None:
    """The checkpoint a simulated run uses: the shipped one by default, None for the oracle."""
    from models.shipped import ORACLE, resolve_model

    if spec == ORACLE:
        return None
    return resolve_model(spec or "shipped", kind)


def _jsonable(value: object) -> object:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, Selection):
        return value.value
    return value


def explore(
    db: str,
    out: Path,
    sim: int | None = None,
    ros1: str | None = None,
    ros2: bool = False,
    site: str = "field",
    size: str = "20x20",
    robot: Path = SIM_ROBOT,
    map: str | None = None,
    selection: SelectionName = "kinematic",
    max_minutes: float = 30.0,
    seed: int = 0,
    goal_timeout_s: float = 30.0,
    trav: str | None = None,
    bc: str | None = None,
    oracle: bool = False,
    backbone_weights: Path | None = None,
    json: bool = False,
    record: Path | None = None,
    mcap: bool = True,
    live: bool = False,
    port: int = 8081,
    plan_threshold: str = "0.5",
) -> None:
    """Explore a zone by frontiers, writing the map into the store as it grows, and report.

    With ``--sim SEED`` the robot is the simulated Husky in procedural site SEED (a 20 m x 20 m
    test site unless ``--size`` says otherwise). It explores with the shipped models
    (``data/models/trav-sim`` and ``bc-sim``, trained on simulated sites) unless ``--trav`` and
    ``--bc`` name other checkpoint folders; ``--oracle`` (or ``--trav oracle --bc oracle``)
    puts the simulator's ground-truth stand-ins in their place, an upper bound that the report
    labels as such. A ROS robot (``--ros1``, ``--ros2``) needs both models named. Writes
    ``OUT/report.json``, ``OUT/map.png`` and ``OUT/config.json``; ``--json`` prints the report as
    one JSON object instead of text.

    The run is recorded as one MCAP file of ROS 2 messages on the robot config's topics (three
    cameras, GPS, IMU, odometry and cmd_vel): ``MAP.mcap`` next to the store unless ``--record``
    names another file; ``topomap ingest MAP.mcap --robot ROBOT.yaml`` reads it back. The file
    is flushed every second, so a killed run leaves every complete chunk readable.
    ``--live`` serves a viser view at http://127.0.0.1:PORT that shows the map growing (nodes by
    height, edges by state, frontiers), the robot with its command and the planned path.

    Examples:
        topomap explore --sim 11 --db runs/explore.sqlite --out runs/explore-11
        topomap explore --sim 11 --oracle --db runs/explore.sqlite --out runs/oracle-11
        topomap explore --sim 11 --trav runs/A --bc runs/B --db runs/x.sqlite --out runs/x11
        topomap explore --sim 12 --selection euclidean --db runs/explore.sqlite --out runs/e12
        topomap explore --sim 3 --size 30x30 --json --db runs/x.sqlite --out runs/x
        topomap explore --sim 11 --live --port 8081 --db runs/x.sqlite --out runs/x11
        topomap explore --sim 11 --record runs/x11.mcap --db runs/x.sqlite --out runs/x11
        topomap explore --ros1 http://husky:11311 --robot data/robots/husky-oakd.yaml
            --trav runs/A --bc runs/B --map gault-1 --db runs/field.sqlite --out runs/g1
        topomap explore --ros2 --robot data/robots/husky-oakd.yaml --trav runs/A --bc runs/B
            --map gault-2 --db runs/field.sqlite --out runs/g2

    Args:
        db: The store (SQLite path or database URL) the map is written into.
        out: Folder for the report, the map picture and the resolved config.
        sim: Seed of the simulated site to explore.
        ros1: ROS master URI of a ROS 1 robot to explore with (needs --trav and --bc).
        ros2: Explore with a ROS 2 robot (needs --trav and --bc; ROS_DOMAIN_ID picks the domain).
        site: Site name in the store, for ROS runs.
        size: Simulated site size, metres east x north; the zone is the whole site.
        robot: Robot config (cameras, topics, d, r, λ, limits).
        map: Name of the new map (default: explore-SITE-SELECTION).
        selection: Frontier ranking: kinematic (turn-then-drive time) or euclidean.
        max_minutes: Stop after this much (simulated) time.
        seed: Seed of the sensor noise.
        goal_timeout_s: A waypoint not reached in this time marks its edge untraversable.
        trav: Trav_θ checkpoint folder, a shipped model's name, or ``oracle`` (the simulator's
            ground truth); default the shipped ``trav-sim`` for --sim.
        bc: π_θ checkpoint folder, a shipped model's name, or ``oracle`` (the ground-truth
            controller); default the shipped ``bc-sim`` for --sim.
        oracle: Both ground-truth stand-ins (``--trav oracle --bc oracle``): an upper bound.
        backbone_weights: DINOv2 weights for checkpoints built on it.
        json: Print the report as one JSON object instead of text.
        record: The run's MCAP file (default: MAP.mcap next to the store; must not exist).
        mcap: Record the run as MCAP (``--no-mcap``: don't).
        live: Serve a live viser view of the run while it goes on.
        port: Port of the live view (the next free one if taken).
        plan_threshold: Probability a predicted edge needs to be planned on (the paper: 0.5),
            or ``model`` for the threshold Trav_θ was validated at (FP <= 5 %).
    """
    from models.shipped import ORACLE, resolve_model
    from robot.live_view import LiveViewConfig
    from topomap.errors import ConfigError

    if [sim is not None, ros1 is not None, ros2].count(True) != 1:
        raise ConfigError("give exactly one of --sim SEED and --ros1 MASTER_URI, or --ros2 alone")
    if not mcap and record is not None:
        raise ConfigError(f"--record {record} and --no-mcap contradict each other; give one")
    if record is not None and record.suffix != ".mcap":
        raise ConfigError(f"--record {record}: the recording must be a file ending in '.mcap'")
    chosen = Selection(selection)
    target: RecordTarget = (record or "auto") if mcap else None
    view = LiveViewConfig(port=port) if live else None
    threshold = _parse_threshold(plan_threshold)
    if oracle and {trav, bc} - {None, ORACLE}:
        raise ConfigError(f"--oracle contradicts --trav {trav} / --bc {bc}; give one")
    if ros1 is not None or ros2:
        if trav in (None, ORACLE) or bc in (None, ORACLE) or oracle:
            raise ConfigError(
                f"--{'ros2' if ros2 else 'ros1'} needs trained models: --trav FOLDER and --bc "
                "FOLDER (the shipped models are trained on simulated sites only, and a real "
                "robot has no oracle)"
            )
        assert trav is not None and bc is not None
        from robot.explore_ros import run_ros2

        run_ros = partial(run_ros1, ros1) if ros1 is not None else run_ros2
        report = run_ros(
            db, out, robot_path=robot, trav=resolve_model(trav, "trav"),
            bc=resolve_model(bc, "bc"), map_name=map or f"explore-{site}",
            site=site, selection=chosen, max_minutes=max_minutes, goal_timeout_s=goal_timeout_s,
            backbone_weights=backbone_weights, record=target, live=view,
            plan_threshold=threshold,
        )  # fmt: skip
    else:
        assert sim is not None
        report = run_sim(
            sim, db, out, size=size, robot_path=robot, map_name=map, selection=chosen,
            max_minutes=max_minutes, sensor_seed=seed, goal_timeout_s=goal_timeout_s,
            trav=_sim_model(ORACLE if oracle else trav, "trav"),
            bc=_sim_model(ORACLE if oracle else bc, "bc"),
            backbone_weights=backbone_weights, record=target, live=view,
            plan_threshold=threshold,
        ).report  # fmt: skip
    if json:
        import json as json_module

        print(json_module.dumps(report.to_dict()))  # noqa: T201 (CLI output)
    else:
        print(report.to_text())  # noqa: T201 (CLI output)
