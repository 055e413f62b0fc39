"""Build a topological map from a recording and read it back.

Ingests the sample site's one-minute simulated recording (``data/sample/``) into a fresh SQLite
store: a visited node every d = 1 m of travel, edges to the nodes within r = 3 m, frontier nodes
on the free λ cells around them. Then opens the store again, loads the map with its resolved
edge states and prints what it holds.

    python examples/01_build_map.py                 # writes into a temporary folder
    python examples/01_build_map.py --out /tmp/ex1  # keeps the store there
"""

from __future__ import annotations

import tempfile
from collections import Counter
from pathlib import Path

import tyro

from topomap.demo import SAMPLE_DIR, find_sample_recording
from topomap.ingest.pipeline import ingest_recording
from topomap.model import EdgeKind, Traversability
from topomap.resources import SIM_ROBOT
from topomap.robot_config import load_robot_config
from topomap.store import Store


def main(out: Path | None = None) -> None:
    """Ingest the sample recording into ``OUT/sample.sqlite`` and print the map read back.

    Args:
        out: Folder for the store (default: a new temporary folder).
    """
    folder = out or Path(tempfile.mkdtemp(prefix="topomap-ex01-"))
    folder.mkdir(parents=True, exist_ok=True)
    db = folder / "sample.sqlite"
    recording = find_sample_recording(SAMPLE_DIR)
    robot = load_robot_config(SIM_ROBOT)

    with Store.open(db) as store:
        result = ingest_recording(store, recording, robot, site="sim-7-20x20", map_name="sample")
    seconds = result.summary["seconds"]
    print(f"ingested {recording.name} ({result.summary['messages_read']} messages) in {seconds} s")

    with Store.open(db, create=False) as store:  # read back: nothing here is kept in memory
        info = store.get_map("sample")
        topo = store.load_map(info.id)
    kinds = Counter(EdgeKind.from_code(int(k)).value for k in topo.edge_kinds)
    states = Counter(Traversability.from_code(int(s)).value for s in topo.edge_states)
    print(f"map {info.name!r} of site {info.site!r}, ENU origin {info.origin}")
    visited, frontier = int(topo.visited_mask.sum()), int(topo.frontier_mask.sum())
    print(f"{visited} visited nodes, {frontier} frontier nodes")
    print(f"{topo.num_edges} edges by kind: {dict(kinds)}")
    print(f"edges by state: {dict(states)}")
    print(f"store: {db}")


if __name__ == "__main__":
    tyro.cli(main)
