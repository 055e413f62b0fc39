"""Plan a path over a map's traversable edges with A*.

The planner walks only edges known to be traversable: driven ones and those whose resolved
state is traversable; unknown edges are never walked. This example builds the sample map,
plans from its first visited node to the one farthest from it over the driven edges alone (the
robot's own track), then labels the other edges with the simulator's ground truth (as ``topomap
sim label --no-occlusion`` does, as annotator ``oracle``) and plans again: labels open shortcuts.

    python examples/04_plan_path.py [--out FOLDER]
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import tyro

from robot.sim.oracle import label_edges
from robot.sim.site import generate_site, parse_site_name
from robot.sim.truth import compute_truth
from topomap.demo import SAMPLE_DIR, find_sample_recording
from topomap.ingest.pipeline import ingest_recording
from topomap.model import TopoMap
from topomap.planning.astar import map_adjacency, plan_path
from topomap.resources import SIM_ROBOT
from topomap.robot_config import load_robot_config
from topomap.store import ORACLE_ANNOTATOR, LabelRecord, Store


def describe(name: str, topo: TopoMap, start: int, goal: int) -> None:
    """Plan from ``start`` to ``goal`` on ``topo`` and print the path."""
    path = plan_path(map_adjacency(topo), start, goal)
    if path is None:
        print(f"{name}: no path from node {start} to node {goal}")
    else:
        print(f"{name}: {len(path.edges)} edges, {path.length_m:.1f} m: {path.nodes.tolist()}")


def main(out: Path | None = None) -> None:
    """Plan across the sample map before and after labelling it with the ground truth.

    Args:
        out: Folder for the store (default: a new temporary folder).
    """
    (folder := out or Path(tempfile.mkdtemp(prefix="topomap-ex04-"))).mkdir(exist_ok=True)
    with Store.open(folder / "sample.sqlite") as store:
        recording, robot = find_sample_recording(SAMPLE_DIR), load_robot_config(SIM_ROBOT)
        ingest_recording(store, recording, robot, site="sim-7-20x20", map_name="sample")
        info = store.get_map("sample")
        built = store.load_built(info.id)
        if built is None:
            raise SystemExit("the sample map has no nodes")
        visited, p = np.flatnonzero(built.topo.visited_mask), built.topo.positions
        start = int(visited[0])  # to the visited node farthest from it:
        goal = int(visited[np.argmax(np.linalg.norm(p[visited] - p[start], axis=1))])
        describe("as built (driven edges only)", store.load_map(info.id), start, goal)
        site = generate_site(*parse_site_name(info.site))
        labels = label_edges(site, compute_truth(site), built, info.cameras, info.origin)
        store.add_labels(
            info.id, [LabelRecord(lab.edge_index, lab.state, ORACLE_ANNOTATOR) for lab in labels]
        )
        labelled = store.load_map(info.id, annotators=[ORACLE_ANNOTATOR])
    print(f"labelled {len(labels)} edges with the ground truth")
    describe("with the ground-truth labels", labelled, start, goal)


if __name__ == "__main__":
    tyro.cli(main)
