from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from site_factory import lawnmower_map, sim_robot

from labeltool.app import AppConfig
from labeltool.cli import export_labels, import_labels, review
from labeltool.panels.map_view import edge_sources, pick
from topomap.errors import ConfigError
from topomap.model import Traversability
from topomap.store.records import LabelRecord
from topomap.store.store import Store


def test_click_ray_picks_node_then_edge() -> None:
    topo = lawnmower_map(sim_robot()).topo
    above_node = topo.positions[5] + np.array([0.0, 0.0, 10.0])
    hit = pick(topo, above_node, np.array([0.0, 0.0, -1.0]))
    assert (hit.node, hit.edge) == (5, None)
    a, b = topo.edges[0]
    middle = (topo.positions[a] + topo.positions[b]) / 2
    hit = pick(topo, middle + np.array([0.0, 0.0, 10.0]), np.array([0.0, 0.0, -1.0]), 0.1)
    assert hit.node is None and hit.edge is not None
    ea, eb = topo.positions[topo.edges[hit.edge]]
    t = np.clip(np.dot(middle - ea, eb - ea) / np.dot(eb - ea, eb - ea), 0.0, 1.0)
    assert np.linalg.norm(ea + t * (eb - ea) - middle) < 0.1  # the picked edge passes there
    miss = pick(topo, np.array([100.0, 100.0, 10.0]), np.array([0.0, 0.0, -1.0]))
    assert (miss.node, miss.edge) == (None, None)


def test_edge_colours_prefer_human_over_model() -> None:
    topo = lawnmower_map(sim_robot()).topo
    p = np.full(topo.num_edges, np.nan)
    neighbour = [e for e in range(topo.num_edges) if topo.edge(e).kind.value != "driven"][:2]
    p[neighbour] = [0.9, 0.2]
    sources = edge_sources(topo, {neighbour[0]: Traversability.UNTRAVERSABLE}, p)
    assert sources[neighbour[0]] == "human untraversable"
    assert sources[neighbour[1]] == "model untraversable"
    assert sources[0] == "driven"


def test_app_config_needs_token_off_loopback_and_a_real_annotator() -> None:
    with pytest.raises(ConfigError, match="--token is required"):
        AppConfig(host="0.0.0.0")
    with pytest.raises(ConfigError, match="reserved for the simulator's ground truth"):
        AppConfig(annotator="oracle")
    AppConfig(host="0.0.0.0", token="long-enough-token")


def test_review_command_writes_json_without_model(
    site_db: tuple[Path, int], tmp_path: Path
) -> None:
    db, map_id = site_db
    with Store.open(db) as store:
        store.add_labels(map_id, [LabelRecord(3, Traversability.TRAVERSABLE, "ann"),
                                  LabelRecord(3, Traversability.TRAVERSABLE, "bob")])  # fmt: skip
    review(str(db), "forest-a", tmp_path / "review")
    data = json.loads((tmp_path / "review" / "review.json").read_text())
    assert data["confusion"] is None
    assert data["agreement"] == [
        {"annotators": ["ann", "bob"], "edges": 1, "observed": 1.0, "kappa": 1.0}
    ]


def test_export_then_import_command_doubles_labels(
    site_db: tuple[Path, int], tmp_path: Path
) -> None:
    db, map_id = site_db
    with Store.open(db) as store:
        store.add_labels(map_id, [LabelRecord(4, Traversability.UNTRAVERSABLE, "ann", "log")])
    export_labels(str(db), "forest-a", tmp_path / "labels.parquet")
    import_labels(str(db), "forest-a", tmp_path / "labels.parquet")
    with Store.open(db) as store:
        stored = store.labels(map_id)
    assert [(s.edge_index, s.state, s.comment) for s in stored] == [
        (4, Traversability.UNTRAVERSABLE, "log")
    ] * 2
