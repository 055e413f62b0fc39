"""Labels, label snapshots, leases and the resolution of each edge's state."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

from sqlalchemy import ColumnElement, and_, delete, func, or_, select, update
from sqlalchemy.orm import Session

from topomap.consensus import majority
from topomap.errors import StoreError
from topomap.model import EdgeKind, TopoMap, Traversability
from topomap.store.engine import now_ns
from topomap.store.predictions import PredictionStore
from topomap.store.records import (
    LabelRecord,
    StoredLabel,
)
from topomap.store.schema import (
    EdgeLeaseRow,
    EdgeRow,
    LabelRow,
    LabelSnapshotRow,
    MapRow,
    PredictionRow,
    RuntimeMarkRow,
)

ORACLE_ANNOTATOR = "oracle"
"""Labels by the simulator's ground truth; never mixed with human labels."""


class LabelStore(PredictionStore):
    """Human and oracle labels, leases for concurrent annotators, resolved edge states."""

    def load_map(
        self,
        map_id: int,
        *,
        annotators: Sequence[str] | None = None,
        model: str | None = None,
        threshold: float = 0.5,
    ) -> TopoMap:
        """The map with each edge's resolved state.

        Resolution, strongest first: the latest runtime mark; the majority of the latest labels
        per annotator (``annotators``; default every human, i.e. all but ``oracle``; "can't tell"
        abstains; a tie counts as untraversable); the edge-level prediction of ``model``
        (``probability >= threshold`` is traversable); the state the edge was built with.
        Driven edges stay traversable unless a runtime mark says otherwise.
        """
        with self._read() as s:
            topo = self._load_topo(s, map_id)
            states = topo.edge_states.copy()
            if model is not None:
                model_id = self._model_id(s, model)
                for idx, probability in s.execute(
                    select(EdgeRow.idx, PredictionRow.probability)
                    .join(EdgeRow, EdgeRow.id == PredictionRow.edge_id)
                    .where(PredictionRow.model_id == model_id, EdgeRow.map_id == map_id)
                    .order_by(PredictionRow.id)
                ):
                    if topo.edge_kinds[idx] != EdgeKind.DRIVEN.code:
                        states[idx] = (
                            Traversability.TRAVERSABLE.code
                            if probability >= threshold
                            else Traversability.UNTRAVERSABLE.code
                        )
            for idx, state in self._label_states(s, map_id, annotators).items():
                if topo.edge_kinds[idx] != EdgeKind.DRIVEN.code:
                    states[idx] = state.code
            for idx, mark in s.execute(
                select(EdgeRow.idx, RuntimeMarkRow.state)
                .join(EdgeRow, EdgeRow.id == RuntimeMarkRow.edge_id)
                .where(EdgeRow.map_id == map_id)
                .order_by(RuntimeMarkRow.id)
            ):
                states[idx] = Traversability(mark).code
        return topo.with_edge_states(states)

    @staticmethod
    def _standing(s: Session, snapshot_id: int | None) -> ColumnElement[bool]:
        """Filter for labels that count: not retracted (as of the snapshot, if given)."""
        if snapshot_id is None:
            return LabelRow.retracted_ns.is_(None)
        snapshot = s.get(LabelSnapshotRow, snapshot_id)
        if snapshot is None:
            raise StoreError(f"no label snapshot {snapshot_id}")
        return and_(
            LabelRow.id <= snapshot.max_label_id,
            or_(LabelRow.retracted_ns.is_(None), LabelRow.retracted_ns > snapshot.created_ns),
        )

    def _latest_labels(
        self,
        s: Session,
        map_id: int,
        annotators: Sequence[str] | None,
        snapshot_id: int | None = None,
    ) -> dict[tuple[int, str], LabelRow]:
        """(edge index, annotator) -> that annotator's latest standing label on the edge."""
        query = (
            select(LabelRow, EdgeRow.idx)
            .join(EdgeRow, EdgeRow.id == LabelRow.edge_id)
            .where(EdgeRow.map_id == map_id, self._standing(s, snapshot_id))
            .order_by(LabelRow.id)
        )
        if annotators is None:
            query = query.where(LabelRow.annotator != ORACLE_ANNOTATOR)
        else:
            query = query.where(LabelRow.annotator.in_(list(annotators)))
        latest: dict[tuple[int, str], LabelRow] = {}
        for row, idx in s.execute(query):
            latest[(int(idx), row.annotator)] = row
        return latest

    def _label_states(
        self,
        s: Session,
        map_id: int,
        annotators: Sequence[str] | None,
    ) -> dict[int, Traversability]:
        latest = self._latest_labels(s, map_id, annotators)
        return majority({key: Traversability(row.state) for key, row in latest.items()})

    def add_labels(self, map_id: int, labels: Sequence[LabelRecord]) -> list[int]:
        """Store labels for edges of a map (by edge index); returns their ids.

        Raises:
            StoreError: an edge index is not in the map.
        """
        with self._write() as s:
            by_idx = self._edge_ids_of(s, map_id, [label.edge_index for label in labels])
            now = now_ns()
            rows = []
            for label in labels:
                if label.edge_index not in by_idx:
                    count = s.scalar(select(func.count()).where(EdgeRow.map_id == map_id)) or 0
                    raise StoreError(
                        f"map id {map_id} has no edge {label.edge_index} (edges 0..{count - 1})"
                    )
                rows.append(
                    LabelRow(
                        edge_id=by_idx[label.edge_index],
                        state=label.state.value,
                        annotator=label.annotator,
                        comment=label.comment,
                        created_ns=now,
                    )
                )
            s.add_all(rows)
            s.flush()
            return [r.id for r in rows]

    def retract_label(self, label_id: int) -> None:
        """Undo a label: it stays on record, marked retracted, and no longer counts."""
        with self._write() as s:
            result = s.execute(
                update(LabelRow)
                .where(LabelRow.id == label_id, LabelRow.retracted_ns.is_(None))
                .values(retracted_ns=now_ns())
            )
            if result.rowcount != 1:  # type: ignore[attr-defined]
                raise StoreError(f"no standing label with id {label_id}")

    def labels(
        self, map_id: int, *, include_retracted: bool = False, snapshot_id: int | None = None
    ) -> list[StoredLabel]:
        """Every standing label on the map's edges, oldest first.

        Args:
            map_id: The map.
            include_retracted: Also return labels that were undone.
            snapshot_id: Only the labels that stood in this snapshot (see
                :meth:`snapshot_labels`), so a training run's data can be reproduced.
        """
        with self._read() as s:
            query = (
                select(LabelRow, EdgeRow.idx)
                .join(EdgeRow, EdgeRow.id == LabelRow.edge_id)
                .where(EdgeRow.map_id == map_id)
                .order_by(LabelRow.id)
            )
            if not include_retracted or snapshot_id is not None:
                query = query.where(self._standing(s, snapshot_id))
            return [
                StoredLabel(
                    id=r.id,
                    edge_index=int(idx),
                    state=Traversability(r.state),
                    annotator=r.annotator,
                    comment=r.comment,
                    created_ns=r.created_ns,
                )
                for r, idx in s.execute(query)
            ]

    def label_counts(
        self, map_id: int | None = None, *, annotators: Sequence[str] | None = None
    ) -> dict[Traversability, int]:
        """Standing labels (latest per annotator and edge) per state, over one map or all."""
        with self._read() as s:
            map_ids = [map_id] if map_id is not None else list(s.scalars(select(MapRow.id)))
            counts: Counter[Traversability] = Counter()
            for m in map_ids:
                for row in self._latest_labels(s, m, annotators).values():
                    counts[Traversability(row.state)] += 1
        return dict(counts)

    def labelled_edges(self, map_id: int, annotators: Sequence[str] | None = None) -> set[int]:
        """Indices of edges with a standing label (default: by any human annotator)."""
        with self._read() as s:
            return self._labelled_among(s, map_id, None, annotators)

    def labelled_among(
        self, map_id: int, edge_indices: Sequence[int], annotators: Sequence[str] | None = None
    ) -> set[int]:
        """Those of ``edge_indices`` with a standing label (default: by any human).

        The rule of :meth:`labelled_edges`, for a few edges without reading the map's labels.
        """
        with self._read() as s:
            return self._labelled_among(s, map_id, edge_indices, annotators)

    @staticmethod
    def _labelled_among(
        s: Session,
        map_id: int,
        edge_indices: Sequence[int] | None,
        annotators: Sequence[str] | None,
    ) -> set[int]:
        """Edges with a standing label by ``annotators`` (None: humans), of all or a few."""
        query = (
            select(EdgeRow.idx)
            .join(LabelRow, LabelRow.edge_id == EdgeRow.id)
            .where(EdgeRow.map_id == map_id, LabelRow.retracted_ns.is_(None))
            .distinct()
        )
        if edge_indices is not None:
            wanted = sorted({int(e) for e in edge_indices})
            if not wanted:
                return set()
            query = query.where(EdgeRow.idx.in_(wanted))
        if annotators is None:
            query = query.where(LabelRow.annotator != ORACLE_ANNOTATOR)
        else:
            query = query.where(LabelRow.annotator.in_(list(annotators)))
        return {int(idx) for idx in s.scalars(query)}

    def snapshot_labels(self, description: str = "") -> int:
        """Freeze the current set of labels; returns a snapshot id for :meth:`labels`."""
        with self._write() as s:
            max_id = s.scalar(select(func.max(LabelRow.id))) or 0
            row = LabelSnapshotRow(
                max_label_id=int(max_id), description=description, created_ns=now_ns()
            )
            s.add(row)
            s.flush()
            return row.id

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
        with self._write() as s:
            s.execute(select(MapRow.id).where(MapRow.id == map_id).with_for_update(key_share=True))
            by_idx = self._edge_ids_of(s, map_id, candidates)
            wanted = [by_idx[c] for c in candidates if c in by_idx]
            index_of = {i: idx for idx, i in by_idx.items()}
            held = {
                edge_id: (owner, expires)
                for edge_id, owner, expires in s.execute(
                    select(
                        EdgeLeaseRow.edge_id, EdgeLeaseRow.annotator, EdgeLeaseRow.expires_ns
                    ).where(EdgeLeaseRow.edge_id.in_(wanted))
                )
            }
            labelled = (
                self._labelled_among(s, map_id, list(by_idx), None) if skip_labelled else set()
            )
            for edge_id in wanted:
                if index_of[edge_id] in labelled:
                    continue
                owner_expires = held.get(edge_id)
                if owner_expires is not None:
                    owner, expires = owner_expires
                    if owner != annotator and expires > now:
                        continue
                    s.execute(delete(EdgeLeaseRow).where(EdgeLeaseRow.edge_id == edge_id))
                s.add(
                    EdgeLeaseRow(
                        edge_id=edge_id,
                        annotator=annotator,
                        expires_ns=now + round(duration_s * 1e9),
                    )
                )
                s.flush()
                return index_of[edge_id]
        return None

    def release_lease(self, map_id: int, edge_index: int, annotator: str) -> None:
        """Give back ``annotator``'s lease on an edge (no-op when not held)."""
        with self._write() as s:
            edge_id = s.scalar(
                select(EdgeRow.id).where(EdgeRow.map_id == map_id, EdgeRow.idx == edge_index)
            )
            s.execute(
                delete(EdgeLeaseRow).where(
                    EdgeLeaseRow.edge_id == edge_id, EdgeLeaseRow.annotator == annotator
                )
            )
