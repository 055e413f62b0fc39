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
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from topomap.planning.heuristic import Selection

if TYPE_CHECKING:
    from robot.explorer import RunResult
    from robot.report import RunReport

logger = logging.getLogger(__name__)

SIM_ROBOT = Path(__file__).resolve().parents[1] / "data" / "robots" / "sim-husky.yaml"

SelectionName = Literal["kinematic", "euclidean"]


@dataclass(frozen=True, slots=True)
class SimRun:
    """A finished simulated exploration run."""

    result: RunResult
    report: RunReport


def run_sim(
    seed: int,
    db: Path,
    out: Path,
    *,
    size: str = "20x20",
    robot_path: Path = SIM_ROBOT,
    map_name: str | None = None,
    selection: Selection = Selection.KINEMATIC,
    max_minutes: float = 30.0,
    sensor_seed: int = 0,
    goal_timeout_s: float = 30.0,
) -> SimRun:
    """Explore simulated site ``seed`` with the oracle stand-ins for Trav_θ and π_θ.

    Writes into ``out``: ``report.json``, ``map.png`` and ``config.json`` (the resolved run
    settings). The map goes into the store at ``db`` node by node.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    import dataclasses

    import numpy as np

    from robot.backends.oracle import OracleController, OracleEdgeScorer
    from robot.backends.sim import SimBackend
    from robot.explorer import Explorer, ExplorerConfig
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
    from topomap.planning.explore import ExploreConfig
    from topomap.robot_config import load_robot_config
    from topomap.store import Store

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
    config = ExplorerConfig(
        explore=ExploreConfig(
            selection=selection,
            max_speed_mps=robot.limits.v_max_mps,
            max_turn_radps=robot.limits.omega_max_radps,
            goal_timeout_s=goal_timeout_s,
        ),
        max_duration_s=max_minutes * 60.0,
    )
    out.mkdir(parents=True, exist_ok=True)
    settings = {
        "site_seed": seed, "size": size, "robot": str(robot_path), "map": name, "db": str(db),
        "selection": selection.value, "sensor_seed": sensor_seed, "trav": "oracle",
        "bc": "oracle", "zone_cells": cells, "explorer": _jsonable(asdict(config)),
    }  # fmt: skip
    (out / "config.json").write_text(json.dumps(settings, indent=2) + "\n")
    with SimBackend(site, robot, sensor_seed) as backend, Store.open(db, create=True) as store:
        cameras = tuple(c.model() for c in robot.cameras)
        scorer = OracleEdgeScorer(site, backend.truth, cameras, site.origin)
        controller = OracleController(
            site, backend.truth, site.origin, robot.limits.v_max_mps, robot.limits.omega_max_radps
        )
        explorer = Explorer(
            backend, store, robot, scorer, controller,
            site=site.name, map_name=name, origin=site.origin, config=config, trav_path="oracle",
        )  # fmt: skip
        result = explorer.run()
        topo = store.load_map(result.map_id, model=scorer.name)
        built = store.load_built(result.map_id)
        positions = site_positions(topo, result, site)
        coverage = truth_coverage(topo, frontiers, site, backend.truth, positions)
        truth_states: dict[int, float] = {}
        if built is not None:
            edges = [r.edge for r in result.interventions if r.edge is not None]
            truth_states = scorer.score_edges(
                built, np.array(edges, dtype=np.int64), lambda _: {}
            ).edges
        causes = classify_interventions(result, lambda e: truth_states.get(e, 0.0) >= 0.5)
        report = make_report(
            result, coverage, frontiers, selection.value, causes,
            turned_rad=backend.turned_rad, distance_m=backend.odometer_m,
        )  # fmt: skip
        save_report_json(report, out / "report.json")
        save_map_picture(
            topo, out / "map.png", result.trajectory[:, :2], frontiers,
            title=f"{name}: coverage {100 * report.coverage:.0f} %",
        )  # fmt: skip
    return SimRun(result, report)


def _jsonable(value: object) -> object:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, Selection):
        return value.value
    return value


def explore(
    db: Path,
    out: Path,
    sim: int | None = None,
    size: str = "20x20",
    robot: Path = SIM_ROBOT,
    map: str | None = None,
    selection: SelectionName = "kinematic",
    max_minutes: float = 30.0,
    seed: int = 0,
    goal_timeout_s: float = 30.0,
    json: bool = False,
) -> None:
    """Explore a zone by frontiers, writing the map into the store as it grows, and report.

    With ``--sim SEED`` the robot is the simulated Husky in procedural site SEED (a 20 m x 20 m
    test site unless ``--size`` says otherwise); Trav_θ and π_θ are the simulator's ground-truth
    oracles (upper bounds) until the trained-model adapters land. Writes ``OUT/report.json``,
    ``OUT/map.png`` and ``OUT/config.json``; ``--json`` also prints the report as one JSON object.

    Examples:
        topomap explore --sim 11 --db runs/explore.sqlite --out runs/explore-11
        topomap explore --sim 12 --selection euclidean --db runs/explore.sqlite --out runs/e12
        topomap explore --sim 3 --size 30x30 --json --db runs/x.sqlite --out runs/x

    Args:
        db: The store (SQLite path or database URL) the map is written into.
        out: Folder for the report, the map picture and the resolved config.
        sim: Seed of the simulated site to explore.
        size: Simulated site size, metres east x north; the zone is the whole site.
        robot: Robot config (cameras, topics, d, r, λ, limits).
        map: Name of the new map (default: explore-SITE-SELECTION).
        selection: Frontier ranking: kinematic (turn-then-drive time) or euclidean.
        max_minutes: Stop after this much (simulated) time.
        seed: Seed of the sensor noise.
        goal_timeout_s: A waypoint not reached in this time marks its edge untraversable.
        json: Print the report as one JSON object instead of text.
    """
    from topomap.errors import ConfigError

    if sim is None:
        raise ConfigError(
            "--sim SEED is required: the ROS backends run through robot.backends.ros1 / ros2 "
            "and are not wired to this command yet"
        )
    run = run_sim(
        sim, db, out, size=size, robot_path=robot, map_name=map,
        selection=Selection(selection), max_minutes=max_minutes, sensor_seed=seed,
        goal_timeout_s=goal_timeout_s,
    )  # fmt: skip
    if json:
        import json as json_module

        print(json_module.dumps(run.report.to_dict()))  # noqa: T201 (CLI output)
    else:
        print(run.report.to_text())  # noqa: T201 (CLI output)
