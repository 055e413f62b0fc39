"""Runtime marks: what the robot found an edge to be while driving, kept apart from labels."""

from __future__ import annotations

from collections.abc import Iterator

from sqlalchemy import select
from sqlalchemy.orm import Session

from topomap.errors import StoreError
from topomap.model import Traversability
from topomap.store.edges import edge_id
from topomap.store.engine import Database, now_ns
from topomap.store.labels import map_of_edge
from topomap.store.schema import EdgeRow, RuntimeMarkRow


class RuntimeMarkRepository:
    """Edge states the explorer sets at run time; they override labels on load."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def add_runtime_mark(
        self, map_id: int, edge_index: int, state: Traversability, cause: str
    ) -> None:
        """Record that the robot found an edge ``state`` at run time (kept apart from labels)."""
        with self._db.write() as s:
            marked = edge_id(s, map_id, edge_index)
            if marked is None:
                raise StoreError(f"map id {map_id} has no edge {edge_index}")
            s.add(
                RuntimeMarkRow(edge_id=marked, state=state.value, cause=cause, created_ns=now_ns())
            )


def runtime_mark_states(
    s: Session, map_id: int, *, is_mark_scan: bool = False
) -> Iterator[tuple[int, Traversability]]:
    """(edge index, state) of every runtime mark on a map, oldest first.

    With ``is_mark_scan`` the query walks the store's marks and looks their edges up (see
    :func:`topomap.store.labels.map_of_edge`).
    """
    for idx, mark in s.execute(
        select(EdgeRow.idx, RuntimeMarkRow.state)
        .join(EdgeRow, EdgeRow.id == RuntimeMarkRow.edge_id)
        .where(map_of_edge(is_mark_scan) == map_id)
        .order_by(RuntimeMarkRow.id)
    ):
        yield int(idx), Traversability(mark)
