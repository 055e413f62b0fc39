"""topomap.store.geojson: the map as GeoJSON in WGS 84."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from store_factories import ORIGIN, site_db

from topomap.cli import main
from topomap.geometry.geodesy import LocalFrame
from topomap.robot_config import RobotConfig
from topomap.store.store import Store


def test_geojson_export_places_nodes_in_wgs84(tmp_path: Path, robot: RobotConfig) -> None:
    db = site_db(tmp_path, robot)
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
