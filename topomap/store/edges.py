"""Row lookups within a transaction: a map's edge indices (and node images) to database ids."""

from __future__ import annotations

from collections.abc import Collection, Sequence

from sqlalchemy import select
from sqlalchemy.orm import Session

from topomap.store.schema import EdgeRow, ImageRow

IN_CHUNK = 500
"""Indices per ``IN (...)`` query."""


def edge_ids_of(s: Session, map_id: int, indices: Sequence[int]) -> dict[int, int]:
    """Edge index -> database edge id, for just ``indices`` (absent ones left out)."""
    out: dict[int, int] = {}
    wanted = sorted(set(indices))
    for start in range(0, len(wanted), IN_CHUNK):
        chunk = wanted[start : start + IN_CHUNK]
        out.update(
            (int(idx), int(i))
            for i, idx in s.execute(
                select(EdgeRow.id, EdgeRow.idx).where(
                    EdgeRow.map_id == map_id, EdgeRow.idx.in_(chunk)
                )
            )
        )
    return out


def edge_indices(s: Session, map_id: int) -> dict[int, int]:
    """Database edge id -> edge index, for every edge of the map."""
    return {
        int(i): int(idx)
        for i, idx in s.execute(select(EdgeRow.id, EdgeRow.idx).where(EdgeRow.map_id == map_id))
    }


def edge_id(s: Session, map_id: int, edge_index: int) -> int | None:
    """The database id of one edge of the map, or None when the map has no such edge."""
    found = s.scalar(select(EdgeRow.id).where(EdgeRow.map_id == map_id, EdgeRow.idx == edge_index))
    return None if found is None else int(found)


def image_ids_of(
    s: Session, map_id: int, nodes: Collection[int] | None
) -> dict[tuple[int, str], int]:
    """(node index, camera) -> image id, for the images of ``nodes`` (None: every node)."""
    query = select(ImageRow.id, ImageRow.node_idx, ImageRow.camera).where(ImageRow.map_id == map_id)
    if nodes is None:
        return {(int(node), str(camera)): int(i) for i, node, camera in s.execute(query)}
    out: dict[tuple[int, str], int] = {}
    wanted = sorted(nodes)
    for start in range(0, len(wanted), IN_CHUNK):
        chunk = wanted[start : start + IN_CHUNK]
        found = s.execute(query.where(ImageRow.node_idx.in_(chunk)))
        out.update(((int(node), str(camera)), int(i)) for i, node, camera in found)
    return out
