"""A map's nodes and edges as GeoJSON in WGS84, for GIS tools."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from topomap.geometry.geodesy import LocalFrame
from topomap.model import EdgeKind, NodeKind, TopoMap, Traversability, Visibility
from topomap.store.records import MapInfo


def map_to_geojson(info: MapInfo, topo: TopoMap) -> dict[str, object]:
    """A GeoJSON FeatureCollection: one Point per node, one LineString per edge.

    Coordinates are (longitude, latitude, ellipsoidal height) as RFC 7946 orders them; edge
    features carry ``kind``, ``state`` (resolved) and ``visibility``.
    """
    frame = LocalFrame(info.origin)
    lat, lon, alt = frame.to_wgs84(topo.positions)
    coords = np.stack([lon, lat, alt], axis=-1).reshape(-1, 3).round(9).tolist()
    features: list[dict[str, object]] = []
    for i in range(topo.num_nodes):
        features.append(
            {
                "type": "Feature",
                "geometry": {"type": "Point", "coordinates": coords[i]},
                "properties": {
                    "feature": "node",
                    "index": i,
                    "kind": NodeKind.from_code(int(topo.node_kinds[i])).value,
                    "stamp_ns": int(topo.stamps_ns[i]),
                },
            }
        )
    for e in range(topo.num_edges):
        a, b = (int(v) for v in topo.edges[e])
        features.append(
            {
                "type": "Feature",
                "geometry": {"type": "LineString", "coordinates": [coords[a], coords[b]]},
                "properties": {
                    "feature": "edge",
                    "index": e,
                    "a": a,
                    "b": b,
                    "kind": EdgeKind.from_code(int(topo.edge_kinds[e])).value,
                    "state": Traversability.from_code(int(topo.edge_states[e])).value,
                    "visibility": Visibility.from_code(int(topo.edge_visibility[e])).value,
                },
            }
        )
    return {
        "type": "FeatureCollection",
        "name": info.name,
        "properties": {
            "site": info.site,
            "origin": {
                "lat_deg": info.origin.lat_deg,
                "lon_deg": info.origin.lon_deg,
                "alt_m": info.origin.alt_m,
            },
        },
        "features": features,
    }


def save_geojson(path: Path, info: MapInfo, topo: TopoMap) -> None:
    """Write :func:`map_to_geojson` to ``path`` (atomically: temp file, then rename)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(map_to_geojson(info, topo)), encoding="utf-8")
    tmp.replace(path)
