"""Explore the sample site in the simulator for one minute, with ground-truth stand-ins.

The explorer takes a visited node every d = 1 m, scores the new edges, picks the frontier node
that is cheapest to reach (turn, then drive) and sends a waypoint to the goal controller, five
times a second. Here the simulator's ground truth stands in for Trav_θ and π_θ (much as
``topomap explore --sim 7 --oracle`` does; without ``--oracle`` it runs the shipped models,
slower on a CPU), so this is the upper bound of what the learned models can reach. The run
writes its map into a store; the example prints the run's numbers and the zone's coverage and
saves the map picture (the palette of the labeling app and the live view).

    python examples/05_explore_sim.py [--out FOLDER] [--minutes 1]
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import tyro

from robot.backends.oracle import OracleController, OracleEdgeScorer
from robot.backends.sim import SimBackend
from robot.explorer import Explorer, ExplorerConfig
from robot.report import save_map_picture, site_positions, truth_coverage
from robot.sim.site import generate_site, parse_site_name
from topomap.config import FrontierConfig
from topomap.resources import SIM_ROBOT
from topomap.robot_config import load_robot_config
from topomap.store import Store


def main(out: Path | None = None, minutes: float = 1.0) -> None:
    """Explore the sample site (``sim-7-20x20``) for ``minutes`` of simulated time.

    Args:
        out: Folder for the store and ``map.png`` (default: a new temporary folder).
        minutes: Simulated time the run may take.
    """
    folder = out or Path(tempfile.mkdtemp(prefix="topomap-ex05-"))
    folder.mkdir(parents=True, exist_ok=True)
    site = generate_site(*parse_site_name("sim-7-20x20"))
    robot = load_robot_config(SIM_ROBOT)
    frontiers = FrontierConfig(cell_size_m=robot.frontiers.cell_size_m, zone_cells=10)  # 20 m
    robot = dataclasses.replace(robot, frontiers=frontiers)
    config = ExplorerConfig(max_duration_s=60.0 * minutes)
    with SimBackend(site, robot, seed=0) as sim, Store.open(folder / "explore.sqlite") as store:
        cameras = tuple(c.model() for c in robot.cameras)
        scorer = OracleEdgeScorer(site, sim.truth, cameras, site.origin)
        controller = OracleController(site, sim.truth, site.origin)
        explorer = Explorer(sim, store, robot, scorer, controller, site=site.name,
                            map_name="explore", origin=site.origin, config=config)  # fmt: skip
        result = explorer.run()
        topo = store.load_map(result.map_id, model=scorer.name)
        positions = site_positions(topo, result, site)
        coverage = truth_coverage(topo, frontiers, site, sim.truth, positions)
    print(
        f"run ended after {result.duration_s:.0f} s ({result.end.value}): {result.nodes} nodes, "
        f"{result.distance_m:.1f} m driven, {len(result.interventions)} interventions"
    )
    print(f"coverage {coverage.coverage:.0%} of the zone's {coverage.reachable_cells} cells")
    save_map_picture(topo, folder / "map.png", result.trajectory[:, :2], frontiers)
    print(f"wrote {folder / 'map.png'}")


if __name__ == "__main__":
    tyro.cli(main)
