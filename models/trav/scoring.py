"""Scoring whole maps in the store with Trav_θ and writing the predictions back."""

from __future__ import annotations

import hashlib
import logging
import time

import numpy as np
import torch

from models.datasets.trav import decode_image, goals_in_camera
from models.trav.predict import MapPrediction, TravPredictor, combine_edges, encode_goals_array
from topomap.store import Store

logger = logging.getLogger(__name__)


def predict_map(store: Store, map_name: str, predictor: TravPredictor) -> MapPrediction:
    """Trav_θ's image- and edge-level probabilities for every sighting in a map.

    Every visibility row (an end of an edge seen in an image of the other end) is scored; edges
    whose ends see each other in no image get no prediction (they stay UNKNOWN).
    """
    began = time.perf_counter()
    info = store.get_map(map_name)
    built = store.load_built(info.id)
    if built is None or len(built.visibility.viewer) == 0:
        return MapPrediction({}, [])
    topo, vis = built.topo, built.visibility
    goals = goals_in_camera(topo, vis, info.cameras)
    images: dict[tuple[int, str], str] = {}
    blobs: dict[str, bytes] = {}
    for viewer in np.unique(vis.viewer).tolist():
        for record in store.node_images(info.id, viewer):
            sha = hashlib.sha256(record.data).hexdigest()
            images[(viewer, record.camera)] = sha
            blobs[sha] = record.data
    edge_of = {}
    for e, (a, b) in enumerate(topo.edges.tolist()):
        edge_of[(a, b)] = edge_of[(b, a)] = e
    keep, shas, edges = [], [], []
    for k in range(len(vis.viewer)):
        key = (int(vis.viewer[k]), info.cameras[int(vis.camera[k])].name)
        if key in images:
            keep.append(k)
            shas.append(images[key])
            edges.append(edge_of[(int(vis.viewer[k]), int(vis.target[k]))])
    unique = list(dict.fromkeys(shas))
    position = {s: i for i, s in enumerate(unique)}
    reduced = predictor.reduced_features(unique, lambda sha: decode_image(blobs[sha], sha))
    rows = np.array(keep, dtype=np.int64)
    wh = np.array(
        [[info.cameras[c].width, info.cameras[c].height] for c in vis.camera[rows]], np.float64
    ).reshape(-1, 2)
    goal = encode_goals_array(
        goals[rows], vis.pixel[rows], wh, topo.frontier_mask[vis.target[rows]], predictor
    )
    probs = (
        predictor.score_pairs(
            reduced, torch.tensor([position[s] for s in shas], dtype=torch.int64), goal
        )
        .numpy()
        .astype(np.float64)
    )
    image_rows = [
        (int(vis.viewer[k]), info.cameras[int(vis.camera[k])].name, int(vis.target[k]), float(p))
        for k, p in zip(keep, probs.tolist(), strict=True)
    ]
    edge_probs = combine_edges(np.array(edges, dtype=np.int64), probs)
    logger.info(
        "%s: scored %d sightings of %d edges in %d images in %.1f s",
        map_name,
        len(keep),
        len(edge_probs),
        len(unique),
        time.perf_counter() - began,
    )
    return MapPrediction(edge_probs, image_rows)


def write_predictions(
    store: Store,
    map_name: str,
    model_name: str,
    prediction: MapPrediction,
    *,
    checkpoint: str,
    config: dict[str, object],
    label_snapshot_id: int | None,
    parent: str | None = None,
) -> int:
    """Register the model (idempotent by name) and replace its predictions on the map.

    ``parent`` is the model it was fine-tuned from, recorded with it.

    Returns:
        The model's id in the store.
    """
    model_id = store.register_model(
        model_name, "trav", checkpoint, config, label_snapshot_id=label_snapshot_id, parent=parent
    )
    info = store.get_map(map_name)
    store.add_predictions(
        info.id, model_name, prediction.edge_probabilities, prediction.image_probabilities
    )
    logger.info(
        "wrote %d edge and %d image predictions of %r on %s",
        len(prediction.edge_probabilities),
        len(prediction.image_probabilities),
        model_name,
        map_name,
    )
    return model_id
