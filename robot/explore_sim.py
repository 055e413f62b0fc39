"""``topomap explore --sim``: frontier exploration of a procedural site in the simulator.

:func:`run_sim` builds the site and the simulated Husky, loads Trav_θ and π_θ (or puts the
simulator's ground-truth stand-ins in their place), runs the :class:`~robot.explorer.Explorer`
into the store (recorded and shown live when asked) and writes the report, with coverage
measured against the site's ground truth. :mod:`robot.explore_cli` dispatches ``--sim`` here.
MuJoCo, torch and the store are imported inside the functions, so ``topomap --help`` stays fast.
"""

from __future__ import annotations

import json
import math
import os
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
from topomap.resources import SIM_ROBOT

if TYPE_CHECKING:
    from robot.backends.oracle import OracleEdgeScorer
    from robot.backends.sim import SimBackend
    from robot.explorer import EdgeScorer, GoalController, RunResult
    from robot.live_view import LiveViewConfig
    from robot.report import RunReport
    from robot.sim.site import Site
    from topomap.robot_config import RobotConfig
    from topomap.store import Store


@dataclass(frozen=True, slots=True)
class SimRun:
    """A finished simulated exploration run."""

    result: RunResult
    report: RunReport
    recording: Path | None = None
    """The run's MCAP recording, if one was written."""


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
    tuning: ExploreTuning | None = None,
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
    ``"model"`` for the threshold ``trav`` was validated at (its ``stats.json``). ``tuning`` is
    what the run changes beyond the paper's explorer (:class:`~robot.explore_run.ExploreTuning`;
    all off by default).
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    import dataclasses

    from robot.backends.oracle import OracleController, OracleEdgeScorer
    from robot.backends.sim import SimBackend
    from robot.explorer import Explorer
    from robot.sim.site import SiteConfig, generate_site, parse_size
    from topomap.config import FrontierConfig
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
        threshold=plan_threshold_of(plan_threshold, trav), tuning=tuning,
    )  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    recording = recording_path(record, db, name)
    settings = {
        "site_seed": seed, "size": size, "robot": str(robot_path), "map": name,
        "db": str(parse_db(db)),
        "selection": selection.value, "sensor_seed": sensor_seed,
        "trav": str(trav) if trav else "oracle", "bc": str(bc) if bc else "oracle",
        "plan_threshold": config.threshold, "zone_cells": cells,
        "explorer": jsonable(asdict(config)),
        "record": str(recording) if recording else None,
        "live": jsonable(asdict(live)) if live else None,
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
        scorer, controller = _learned(robot, trav, bc, backbone_weights, scorer, controller)
        driven, state = wrap_recorder(stack, backend, robot, recording)
        explorer = Explorer(
            driven, store, robot, scorer, controller, site=site.name, map_name=name,
            origin=site.origin, config=config, trav_path=str(trav) if trav else "oracle",
        )  # fmt: skip
        start_live_view(stack, db, name, live, scorer.name, config, state, explorer)
        result = explorer.run()
        stack.close()  # the recording is complete before the report is written
        models = report_models(trav, bc)
        report = _write_report(
            result, store, scorer.name, site, backend, oracle, robot, selection, models, out,
            title=name,
        )  # fmt: skip
    return SimRun(result, report, recording)


def _learned(
    robot: RobotConfig,
    trav: Path | None,
    bc: Path | None,
    backbone_weights: Path | None,
    scorer: EdgeScorer,
    controller: GoalController,
) -> tuple[EdgeScorer, GoalController]:
    """Trav_θ and π_θ from their checkpoints; the stand-ins given where one is None."""
    cameras = tuple(c.model() for c in robot.cameras)
    if trav is not None:
        from models.trav.predict import TravPredictor
        from robot.backends.learned import TravEdgeScorer

        predictor = TravPredictor.from_checkpoint(trav, backbone_weights=backbone_weights)
        scorer = TravEdgeScorer(predictor, cameras, f"trav:{trav.name}")
        warn_if_unfit(trav)
    if bc is not None:
        from models.policy.controller import BCController
        from models.policy.policy import load_policy
        from robot.backends.learned import BCGoalController

        policy = load_policy(bc, backbone_weights)
        controller = BCGoalController(BCController(policy), f"bc:{bc.name}")
    return scorer, controller


def _write_report(
    result: RunResult,
    store: Store,
    model: str,
    site: Site,
    backend: SimBackend,
    oracle: OracleEdgeScorer,
    robot: RobotConfig,
    selection: Selection,
    models: dict[str, str],
    out: Path,
    *,
    title: str,
) -> RunReport:
    """The run's report against the site's ground truth, saved with the map picture in ``out``.

    An intervention on a DRIVEN or truly traversable edge is π_θ's (``bc``), on any other edge
    Trav_θ's (``traversability``).
    """
    import numpy as np

    from robot.report import (
        classify_interventions,
        make_report,
        save_map_picture,
        save_report_json,
        site_positions,
        truth_coverage,
    )
    from topomap.model import EdgeKind

    frontiers = robot.frontiers
    topo = store.load_map(result.map_id, model=model)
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
        driven_edges = set(np.flatnonzero(built.topo.edge_kinds == EdgeKind.DRIVEN.code).tolist())
    causes = classify_interventions(
        result, lambda e: e in driven_edges or truth_states.get(e, 0.0) >= 0.5
    )
    report = make_report(
        result, coverage, frontiers, selection.value, causes,
        turned_rad=backend.turned_rad, distance_m=backend.odometer_m, models=models,
    )  # fmt: skip
    save_report_json(report, out / "report.json")
    save_map_picture(
        topo, out / "map.png", result.trajectory[:, :2], frontiers,
        title=f"{title}: coverage {100 * report.coverage:.0f} %",
    )  # fmt: skip
    return report
