"""Edge lookups within a transaction: a map's edge indices to database ids and back."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import select
from sqlalchemy.orm import Session

from topomap.store.schema import EdgeRow

_IN_CHUNK = 500
"""Indices per ``IN (...)`` query."""


def edge_ids_of(s: Session, map_id: int, indices: Sequence[int]) -> dict[int, int]:
    """Edge index -> database edge id, for just ``indices`` (absent ones left out)."""
    out: dict[int, int] = {}
    wanted = sorted(set(indices))
    for start in range(0, len(wanted), _IN_CHUNK):
        chunk = wanted[start : start + _IN_CHUNK]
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
