"""Bulk writes of a map's rows (nodes, edges, images, visibility, samples) in one session."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence

import numpy as np
from sqlalchemy import ColumnElement, func, insert, select
from sqlalchemy.orm import InstrumentedAttribute, Session

from topomap.errors import StoreError
from topomap.graph import BuiltMap
from topomap.model import EdgeKind, NodeKind, Traversability, Visibility
from topomap.store.edges import image_ids_of
from topomap.store.records import ImageRecord, SampleRecord
from topomap.store.schema import (
    EdgeRow,
    ImageBlobRow,
    ImageRow,
    MapRow,
    NodeRow,
    SampleRow,
    VisibilityRow,
)

_CHUNK = 50_000
"""Rows per executemany."""


def insert_graph(
    s: Session,
    map_id: int,
    recording_id: int | None,
    built: BuiltMap,
    first_new_node: int,
    images: Sequence[ImageRecord],
) -> None:
    """Insert a map's new nodes, the edges and visibility rows that touch them, and images.

    Nodes from ``first_new_node`` on are new; image bytes are stored once per content hash.
    """
    topo = built.topo
    node_kind_names = [k.value for k in NodeKind]
    new = range(first_new_node, topo.num_nodes)
    pos, quat = topo.positions, topo.orientations
    node_rows = [
        {
            "map_id": map_id,
            "idx": i,
            "kind": node_kind_names[topo.node_kinds[i]],
            "x_m": float(pos[i, 0]),
            "y_m": float(pos[i, 1]),
            "z_m": float(pos[i, 2]),
            "qx": float(quat[i, 0]),
            "qy": float(quat[i, 1]),
            "qz": float(quat[i, 2]),
            "qw": float(quat[i, 3]),
            "stamp_ns": int(topo.stamps_ns[i]),
            "recording_id": recording_id if topo.node_kinds[i] == NodeKind.VISITED.code else None,
        }
        for i in new
    ]
    bulk_insert(s, NodeRow, node_rows)
    existing_edges = next_index(s, EdgeRow.idx, EdgeRow.map_id == map_id)
    # Edges are in canonical (b, a) order, so the new ones are a tail; np.maximum of the two
    # columns is the row max without numpy's slow reduction over rows of two.
    is_new_edge = np.maximum(topo.edges[:, 0], topo.edges[:, 1]) >= first_new_node
    new_edges = np.nonzero(is_new_edge)[0]
    if len(new_edges) and new_edges[0] < existing_edges:
        raise StoreError("new edges must come after the map's existing edges")
    kinds = [k.value for k in EdgeKind]
    states = [t.value for t in Traversability]
    vis = [v.value for v in Visibility]
    edge_rows = [
        {
            "map_id": map_id,
            "idx": int(e),
            "a_idx": int(topo.edges[e, 0]),
            "b_idx": int(topo.edges[e, 1]),
            "kind": kinds[topo.edge_kinds[e]],
            "state": states[topo.edge_states[e]],
            "visibility": vis[topo.edge_visibility[e]],
        }
        for e in new_edges
    ]
    bulk_insert(s, EdgeRow, edge_rows)
    digests = [content_sha256(image.data) for image in images]
    blobs_present = set()
    for start in range(0, len(digests), 500):
        chunk = set(digests[start : start + 500])
        blobs_present |= set(
            s.scalars(select(ImageBlobRow.sha256).where(ImageBlobRow.sha256.in_(chunk)))
        )
    blob_rows: dict[str, dict[str, object]] = {}
    image_rows = []
    for image, digest in zip(images, digests, strict=True):
        if digest not in blobs_present and digest not in blob_rows:
            blob_rows[digest] = {"sha256": digest, "data": image.data}
        image_rows.append(
            {
                "map_id": map_id,
                "node_idx": image.node_index,
                "camera": image.camera,
                "stamp_ns": image.stamp_ns,
                "sha256": digest,
                "width": image.width,
                "height": image.height,
                "encoding": image.encoding,
                "blob_sha256": digest,
                "path": None,
            }
        )
    bulk_insert(s, ImageBlobRow, list(blob_rows.values()))
    bulk_insert(s, ImageRow, image_rows)
    table = built.visibility
    is_new_vis = (table.viewer >= first_new_node) | (table.target >= first_new_node)
    rows_new = np.nonzero(is_new_vis)[0]
    if len(rows_new):
        names = camera_names(s, map_id)
        # Only the viewers' images: a map-wide read would cost O(nodes) at every node added.
        image_ids = image_ids_of(s, map_id, set(table.viewer[rows_new].tolist()))
        vis_rows: list[dict[str, object]] = []
        for k in rows_new:
            viewer = int(table.viewer[k])
            camera_idx = int(table.camera[k])
            image_id = image_ids.get((viewer, names[camera_idx]))
            if image_id is None:
                raise StoreError(
                    f"visibility row for node {viewer} camera {names[camera_idx]!r} has no image"
                )
            vis_rows.append(
                {
                    "map_id": map_id,
                    "image_id": image_id,
                    "viewer_idx": viewer,
                    "camera_idx": camera_idx,
                    "target_idx": int(table.target[k]),
                    "u_px": float(table.pixel[k, 0]),
                    "v_px": float(table.pixel[k, 1]),
                }
            )
        bulk_insert(s, VisibilityRow, vis_rows)


def next_index(s: Session, index: InstrumentedAttribute[int], where: ColumnElement[bool]) -> int:
    """The highest ``index`` of the rows ``where`` selects, plus one; 0 for none.

    For rows numbered 0, 1, ... (a map's nodes and edges, a recording's samples) that is their
    count, read from the end of a (parent, index) unique index instead of by counting them all.
    """
    found = s.scalar(select(func.max(index)).where(where))
    return 0 if found is None else int(found) + 1


def camera_names(s: Session, map_id: int) -> list[str]:
    """The map's camera names in camera-index order."""
    cameras_json = s.scalar(select(MapRow.cameras_json).where(MapRow.id == map_id))
    return [str(c["name"]) for c in json.loads(cameras_json or "[]")]


def bulk_insert(s: Session, row_type: type[object], rows: Sequence[dict[str, object]]) -> None:
    """Insert ``rows`` into ``row_type``'s table with executemany, in chunks."""
    table = row_type.__table__  # type: ignore[attr-defined]
    for start in range(0, len(rows), _CHUNK):
        s.execute(insert(table), list(rows[start : start + _CHUNK]))


def insert_samples(
    s: Session, recording_id: int, samples: Sequence[SampleRecord], first_seq: int = 0
) -> None:
    """Insert a recording's 5 Hz samples, numbered from ``first_seq``."""
    rows = [
        {
            "recording_id": recording_id,
            "seq": seq,
            "stamp_ns": sample.stamp_ns,
            "x_m": float(sample.position[0]),
            "y_m": float(sample.position[1]),
            "z_m": float(sample.position[2]),
            "qx": float(sample.orientation[0]),
            "qy": float(sample.orientation[1]),
            "qz": float(sample.orientation[2]),
            "qw": float(sample.orientation[3]),
            "cmd_v_mps": sample.cmd_v_mps,
            "cmd_omega_radps": sample.cmd_omega_radps,
            "meas_v_mps": sample.meas_v_mps,
            "meas_omega_radps": sample.meas_omega_radps,
            "image_stamps_json": json.dumps(sample.image_stamps_ns),
            "episode": 0,
            "is_intervention": False,
            "is_collision": False,
        }
        for seq, sample in enumerate(samples, start=first_seq)
    ]
    bulk_insert(s, SampleRow, rows)


def content_sha256(data: bytes) -> str:
    """Hex SHA-256 of ``data``, the key of a stored image."""
    return hashlib.sha256(data).hexdigest()
