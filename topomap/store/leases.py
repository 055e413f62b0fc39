"""Edge leases: which annotator is labelling which edge, so two never get the same one."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import delete, select

from topomap.store.edges import edge_id, edge_ids_of
from topomap.store.engine import Database, now_ns
from topomap.store.labels import labelled_edge_indices
from topomap.store.schema import EdgeLeaseRow, MapRow


class LeaseRepository:
    """Time-limited leases on edges for concurrent annotators."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def acquire_lease(
        self,
        map_id: int,
        candidates: Sequence[int],
        annotator: str,
        duration_s: float,
        *,
        skip_labelled: bool = False,
    ) -> int | None:
        """Lease the first candidate edge not leased to another annotator, atomically.

        A live lease held by ``annotator`` is renewed. Returns the edge index, or None when
        every candidate is leased to someone else (or, with ``skip_labelled``, labelled).

        ``skip_labelled`` also passes over candidates with a standing human label, read in the
        same transaction after the leases: a queue ranked a moment ago may still list an edge
        that another annotator has labelled since and given back (the label is committed
        before the lease is released, so reading the leases first and then the labels never
        misses it).

        Lease writes on one map are serialised: SQLite's ``BEGIN IMMEDIATE`` does it for every
        write; on PostgreSQL the map's row is locked first (``FOR NO KEY UPDATE``, which does
        not block inserts that reference the map), so two annotators choosing at once never
        both see an edge free and then collide on its lease row.
        """
        now = now_ns()
        with self._db.write() as s:
            s.execute(select(MapRow.id).where(MapRow.id == map_id).with_for_update(key_share=True))
            by_idx = edge_ids_of(s, map_id, candidates)
            wanted = [by_idx[c] for c in candidates if c in by_idx]
            index_of = {i: idx for idx, i in by_idx.items()}
            held = {
                held_id: (owner, expires)
                for held_id, owner, expires in s.execute(
                    select(
                        EdgeLeaseRow.edge_id, EdgeLeaseRow.annotator, EdgeLeaseRow.expires_ns
                    ).where(EdgeLeaseRow.edge_id.in_(wanted))
                )
            }
            labelled = (
                labelled_edge_indices(s, map_id, list(by_idx), None) if skip_labelled else set()
            )
            for candidate_id in wanted:
                if index_of[candidate_id] in labelled:
                    continue
                owner_expires = held.get(candidate_id)
                if owner_expires is not None:
                    owner, expires = owner_expires
                    if owner != annotator and expires > now:
                        continue
                    s.execute(delete(EdgeLeaseRow).where(EdgeLeaseRow.edge_id == candidate_id))
                s.add(
                    EdgeLeaseRow(
                        edge_id=candidate_id,
                        annotator=annotator,
                        expires_ns=now + round(duration_s * 1e9),
                    )
                )
                s.flush()
                return index_of[candidate_id]
        return None

    def release_lease(self, map_id: int, edge_index: int, annotator: str) -> None:
        """Give back ``annotator``'s lease on an edge (no-op when not held)."""
        with self._db.write() as s:
            s.execute(
                delete(EdgeLeaseRow).where(
                    EdgeLeaseRow.edge_id == edge_id(s, map_id, edge_index),
                    EdgeLeaseRow.annotator == annotator,
                )
            )
