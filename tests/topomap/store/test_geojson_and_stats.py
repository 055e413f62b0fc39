from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from store_factories import ORIGIN, l_shaped_map, recording_write

from topomap.cli import main
from topomap.geometry.geodesy import LocalFrame
from topomap.robot_config import RobotConfig
from topomap.store.store import Store


def _store(tmp_path: Path, robot: RobotConfig) -> Path:
    db = tmp_path / "s.sqlite"
    with Store.open(db) as store:
        info = store.get_or_create_map("gault", "site-a", ORIGIN, robot)
        store.add_recording(info.id, recording_write(robot, l_shaped_map(robot)))
    return db


def test_geojson_export_places_nodes_in_wgs84(tmp_path: Path, robot: RobotConfig) -> None:
    db = _store(tmp_path, robot)
    out = tmp_path / "site-a.geojson"
    assert main(["export", "geojson", "--db", str(db), "--map", "site-a", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    nodes = [f for f in data["features"] if f["properties"]["feature"] == "node"]
    edges = [f for f in data["features"] if f["properties"]["feature"] == "edge"]
    with Store.open(db, create=False) as store:
        topo = store.load_map(store.get_map("site-a").id)
    assert len(nodes) == topo.num_nodes and len(edges) == topo.num_edges
    lon, lat, alt = np.array([f["geometry"]["coordinates"] for f in nodes]).T
    back = LocalFrame(ORIGIN).to_enu(lat, lon, alt)
    np.testing.assert_allclose(back, topo.positions, atol=1e-3)
    assert {e["properties"]["kind"] for e in edges} >= {"driven", "frontier"}
    assert edges[0]["properties"]["state"] in {"traversable", "untraversable", "unknown"}


def test_stats_json_on_stdout(
    tmp_path: Path, robot: RobotConfig, capsys: pytest.CaptureFixture[str]
) -> None:
    db = _store(tmp_path, robot)
    assert main(["stats", "--db", str(db), "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert stats["site-a"]["nodes"] == 12
    assert stats["site-a"]["edges"]["driven"] == {"traversable": 11}
    assert main(["stats", "--db", str(db)]) == 0
    text = capsys.readouterr().out
    assert "map 'site-a' (site 'gault'): 1 recordings" in text
    assert "driven edges: 11 (traversable 11)" in text


def test_unknown_command_and_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "export geojson" in out and "import folder" in out and "db upgrade" in out
    assert "import-folder" not in out  # a deprecated spelling is not advertised
    assert main(["frobnicate"]) == 2
    assert main(["export"]) == 2
