"""topomap.store.predictions: model predictions and how they resolve edge states."""

from __future__ import annotations

from pathlib import Path

import pytest
from store_factories import site_store

from topomap.errors import StoreError
from topomap.model import Traversability
from topomap.robot_config import RobotConfig
from topomap.store import LabelRecord

T, U, K = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE, Traversability.UNKNOWN


def test_predictions_feed_resolved_states_below_labels(tmp_path: Path, robot: RobotConfig) -> None:
    store, map_id, edges = site_store(tmp_path, robot)
    store.register_model("trav-small-1", "trav", "runs/a", {"backbone": "small"})
    assert store.register_model("trav-small-1", "trav", "runs/a", {}) == 1
    store.add_predictions(map_id, "trav-small-1", {edges[0]: 0.9, edges[1]: 0.2})
    topo = store.load_map(map_id, model="trav-small-1")
    assert topo.edge(edges[0]).state is T and topo.edge(edges[1]).state is U
    store.add_labels(map_id, [LabelRecord(edges[0], U, "ann")])
    assert store.load_map(map_id, model="trav-small-1").edge(edges[0]).state is U
    # New predictions replace the model's old ones.
    store.add_predictions(map_id, "trav-small-1", {edges[1]: 0.7}, [(0, "front", 1, 0.8)])
    assert store.edge_predictions(map_id, "trav-small-1") == {edges[1]: 0.7}
    assert store.image_predictions(map_id, "trav-small-1") == [(0, "front", 1, 0.8)]
    assert store.stats(map_id).predictions == {"trav-small-1": 1}
    with pytest.raises(
        StoreError, match=r"no model 'nope' in the store; models: \['trav-small-1'\]"
    ):
        store.load_map(map_id, model="nope")
    store.close()


def test_prediction_update_keeps_the_other_predictions(tmp_path: Path, robot: RobotConfig) -> None:
    store, map_id, edges = site_store(tmp_path, robot)
    store.register_model("m", "trav", "runs/m", {})
    store.add_predictions(map_id, "m", {edges[0]: 0.9, edges[1]: 0.2}, [(0, "front", 1, 0.8)])
    store.add_predictions(
        map_id, "m", {edges[1]: 0.6, edges[2]: 0.1}, [(0, "front", 1, 0.3)], is_update=True
    )
    assert store.edge_predictions(map_id, "m") == {edges[0]: 0.9, edges[1]: 0.6, edges[2]: 0.1}
    assert store.image_predictions(map_id, "m") == [(0, "front", 1, 0.3)]
    store.close()


def test_prediction_update_replaces_only_the_given_image_target_pairs(
    tmp_path: Path, robot: RobotConfig
) -> None:
    store, map_id, edges = site_store(tmp_path, robot)
    store.register_model("m", "trav", "runs/m", {})
    store.register_model("other", "trav", "runs/o", {})
    rows = [(0, "front", 1, 0.8), (0, "front", 2, 0.7), (1, "front", 2, 0.6), (0, "left", 1, 0.5)]
    store.add_predictions(map_id, "m", {edges[0]: 0.9}, rows)
    store.add_predictions(map_id, "other", {}, [(0, "front", 1, 0.1)])
    store.add_predictions(
        map_id, "m", {}, [(0, "front", 1, 0.2), (1, "front", 2, 0.3)], is_update=True
    )
    assert sorted(store.image_predictions(map_id, "m")) == [
        (0, "front", 1, 0.2), (0, "front", 2, 0.7), (0, "left", 1, 0.5), (1, "front", 2, 0.3),
    ]  # fmt: skip
    assert store.image_predictions(map_id, "other") == [(0, "front", 1, 0.1)]
    assert store.edge_predictions(map_id, "m") == {edges[0]: 0.9}
    with pytest.raises(StoreError, match=r"node 0 has no 'rear' image"):
        store.add_predictions(map_id, "m", {}, [(0, "rear", 1, 0.4)], is_update=True)
    assert len(store.image_predictions(map_id, "m")) == 4
    store.close()
