"""Check values: what a trained model outputs on a fixed map, recorded next to its weights.

A rebuild of a shipped model (``benchmarks/rebuild_model.py``) writes ``check.json`` into the
model folder: Trav_θ's edge probabilities on every scored edge of a map, and π_θ's actions on a
short drive replayed from a map's nodes. The tests recompute them from the shipped files, so a
changed loader, preprocessing step or weights file cannot pass unnoticed.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import cast

import numpy as np
import numpy.typing as npt

from topomap.errors import ConfigError
from topomap.geometry.frames import transform_from_pose
from topomap.ingest.images import decode_compressed_image, parse_compressed_format
from topomap.store import Store

CHECK_FILE = "check.json"
BC_STEPS = 8
"""Control ticks replayed for π_θ's check: the first visited nodes, one frame each."""
BC_GOAL_NODE = 12
"""π_θ drives toward this visited node of the map during its check."""


def trav_check(store: Store, map_name: str, model: Path) -> dict[str, object]:
    """Trav_θ's edge probabilities on ``map_name`` (edge index as text -> probability)."""
    from models.trav.predict import TravPredictor
    from models.trav.scoring import predict_map

    predictor = TravPredictor.from_checkpoint(model)
    prediction = predict_map(store, map_name, predictor)
    edges = {str(e): round(p, 5) for e, p in sorted(prediction.edge_probabilities.items())}
    return {"kind": "trav", "map": map_name, "edge_probabilities": edges}


def bc_check(store: Store, map_name: str, model: Path) -> dict[str, object]:
    """π_θ's actions over :data:`BC_STEPS` frames: the map's first visited nodes, in order.

    Each frame holds a node's camera images and pose at 0.5 m/s; the goal is visited node
    :data:`BC_GOAL_NODE`.
    """
    from models.policy.controller import BCController, Frame
    from models.policy.policy import load_policy

    info = store.get_map(map_name)
    built = store.load_built(info.id)
    if built is None:
        raise ConfigError(f"map {map_name!r} has no nodes to check π_θ on")
    topo = built.topo
    visited = np.flatnonzero(topo.visited_mask)
    if len(visited) <= BC_GOAL_NODE:
        raise ConfigError(
            f"map {map_name!r} has {len(visited)} visited nodes; π_θ's check needs "
            f"{BC_GOAL_NODE + 1}"
        )
    controller = BCController(load_policy(model))
    controller.set_goal(topo.positions[visited[BC_GOAL_NODE]])
    actions = []
    for node in visited[:BC_STEPS].tolist():
        images: dict[str, npt.NDArray[np.uint8]] = {}
        for record in store.node_images(info.id, node):
            fmt = parse_compressed_format(record.encoding)
            images[record.camera] = decode_compressed_image(fmt, record.data).astype(np.uint8)
        pose = transform_from_pose(topo.positions[node], topo.orientations[node])
        step = controller.step(Frame(images, pose, v_mps=0.5, omega_radps=0.0))
        actions.append([round(step.v_mps, 5), round(step.omega_radps, 5)])
    return {"kind": "bc", "map": map_name, "goal_node": BC_GOAL_NODE, "actions": actions}


def write_check(folder: Path, values: dict[str, object]) -> None:
    """Write ``values`` as ``FOLDER/check.json``."""
    (folder / CHECK_FILE).write_text(json.dumps(values, indent=1) + "\n")


def read_check(folder: Path) -> dict[str, object]:
    """The check values recorded in ``folder``.

    Raises:
        ConfigError: the folder has no check file.
    """
    path = folder / CHECK_FILE
    if not path.is_file():
        raise ConfigError(f"{folder}: no {CHECK_FILE} (rebuild the model to record one)")
    return cast(dict[str, object], json.loads(path.read_text()))
