"""Project one node of a map into another node's cameras (the paper's Definition 1).

An image I of node A "sees" node B when P_I, the projection through the camera's model and its
mounting on the robot at A's pose, puts B inside the image; only such images can say whether
the edge A-B is traversable. This example builds the sample map, picks a neighbour edge whose
first end sees the second, projects B into each camera of A with
:func:`topomap.geometry.camera.project`, compares the pixel with the visibility row the ingest
stored, and writes the projections to ``OUT/projection.json``.

    python examples/02_project_node.py [--out FOLDER]
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import tyro

from topomap.demo import SAMPLE_DIR, find_sample_recording
from topomap.geometry.camera import project
from topomap.geometry.frames import transform_from_pose
from topomap.ingest.pipeline import ingest_recording
from topomap.model import EdgeKind, Visibility
from topomap.resources import SIM_ROBOT
from topomap.robot_config import load_robot_config
from topomap.store import Store


def main(out: Path | None = None) -> None:
    """Print where node B of one edge appears in node A's cameras.

    Args:
        out: Folder for the store and the JSON (default: a new temporary folder).
    """
    folder = out or Path(tempfile.mkdtemp(prefix="topomap-ex02-"))
    folder.mkdir(parents=True, exist_ok=True)
    with Store.open(folder / "sample.sqlite") as store:
        recording, robot = find_sample_recording(SAMPLE_DIR), load_robot_config(SIM_ROBOT)
        ingest_recording(store, recording, robot, site="sim-7-20x20", map_name="sample")
        info = store.get_map("sample")
        built = store.load_built(info.id)
    if built is None:
        raise SystemExit("the sample map has no nodes")
    topo, table = built.topo, built.visibility  # table: one row per (viewer, camera, target)

    sees = np.isin(topo.edge_visibility, [Visibility.A_TO_B.code, Visibility.BIDIRECTIONAL.code])
    edge = int(np.flatnonzero(sees & (topo.edge_kinds == EdgeKind.NEIGHBOUR.code))[0])
    a, b = (int(n) for n in topo.edges[edge])
    T_world_a = transform_from_pose(topo.positions[a], topo.orientations[a])  # (4, 4)
    print(f"edge {edge}: node {a} -> node {b}")
    rows: list[dict[str, object]] = []
    for index, camera in enumerate(info.cameras):
        pixels, visible = project(topo.positions[b][None], T_world_a, camera)  # (1, 2), (1,)
        row = np.flatnonzero((table.viewer == a) & (table.target == b) & (table.camera == index))
        stored = table.pixel[row[0]].round(1).tolist() if len(row) else None
        u, v = pixels[0]
        seen = "visible" if visible[0] else "not visible"
        print(f"  {camera.name}: pixel ({u:.1f}, {v:.1f}) {seen}; stored at ingest: {stored}")
        rows.append({"camera": camera.name, "pixel": [u, v], "visible": bool(visible[0]),
                     "stored_pixel": stored})  # fmt: skip
    seen_in = [str(r["camera"]) for r in rows if r["visible"]]
    print(f"node {b} is visible in {len(seen_in)} of node {a}'s {len(rows)} images: {seen_in}")
    result = {"edge": edge, "a": a, "b": b, "cameras": rows}
    (folder / "projection.json").write_text(json.dumps(result, indent=2, default=float) + "\n")


if __name__ == "__main__":
    tyro.cli(main)
