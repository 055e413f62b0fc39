"""Edge labels: adding, retracting, reading, counting and snapshotting them."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

from sqlalchemy import ColumnElement, and_, func, or_, select, update
from sqlalchemy.orm import InstrumentedAttribute, Session

from topomap.consensus import majority
from topomap.errors import StoreError
from topomap.model import Traversability
from topomap.store.edges import edge_ids_of
from topomap.store.engine import Database, now_ns
from topomap.store.records import LabelRecord, StoredLabel
from topomap.store.schema import EdgeRow, LabelRow, LabelSnapshotRow, MapRow

ORACLE_ANNOTATOR = "oracle"
"""Labels by the simulator's ground truth; never mixed with human labels."""


class LabelRepository:
    """Human and oracle labels of a map's edges, and label snapshots."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def add_labels(self, map_id: int, labels: Sequence[LabelRecord]) -> list[int]:
        """Store labels for edges of a map (by edge index); returns their ids.

        Raises:
            StoreError: an edge index is not in the map.
        """
        with self._db.write() as s:
            by_idx = edge_ids_of(s, map_id, [label.edge_index for label in labels])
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
        with self._db.write() as s:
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
        with self._db.read() as s:
            query = (
                select(LabelRow, EdgeRow.idx)
                .join(EdgeRow, EdgeRow.id == LabelRow.edge_id)
                .where(EdgeRow.map_id == map_id)
                .order_by(LabelRow.id)
            )
            if not include_retracted or snapshot_id is not None:
                query = query.where(standing(s, snapshot_id))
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
        with self._db.read() as s:
            map_ids = [map_id] if map_id is not None else list(s.scalars(select(MapRow.id)))
            counts: Counter[Traversability] = Counter()
            for m in map_ids:
                for row in latest_labels(s, m, annotators).values():
                    counts[Traversability(row.state)] += 1
        return dict(counts)

    def labelled_edges(self, map_id: int, annotators: Sequence[str] | None = None) -> set[int]:
        """Indices of edges with a standing label (default: by any human annotator)."""
        with self._db.read() as s:
            return labelled_edge_indices(s, map_id, None, annotators)

    def labelled_among(
        self, map_id: int, edge_indices: Sequence[int], annotators: Sequence[str] | None = None
    ) -> set[int]:
        """Those of ``edge_indices`` with a standing label (default: by any human).

        The rule of :meth:`labelled_edges`, for a few edges without reading the map's labels.
        """
        with self._db.read() as s:
            return labelled_edge_indices(s, map_id, edge_indices, annotators)

    def snapshot_labels(self, description: str = "") -> int:
        """Freeze the current set of labels; returns a snapshot id for :meth:`labels`."""
        with self._db.write() as s:
            max_id = s.scalar(select(func.max(LabelRow.id))) or 0
            row = LabelSnapshotRow(
                max_label_id=int(max_id), description=description, created_ns=now_ns()
            )
            s.add(row)
            s.flush()
            return row.id


def standing(s: Session, snapshot_id: int | None) -> ColumnElement[bool]:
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


def latest_labels(
    s: Session,
    map_id: int,
    annotators: Sequence[str] | None,
    snapshot_id: int | None = None,
    *,
    is_label_scan: bool = False,
) -> dict[tuple[int, str], LabelRow]:
    """(edge index, annotator) -> that annotator's latest standing label on the edge.

    With ``is_label_scan`` the query walks the store's labels and looks their edges up, rather
    than the map's edges looking for labels: cheaper for a large map with few labels.
    """
    query = (
        select(LabelRow, EdgeRow.idx)
        .join(EdgeRow, EdgeRow.id == LabelRow.edge_id)
        .where(map_of_edge(is_label_scan) == map_id, standing(s, snapshot_id))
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


def map_of_edge(is_row_scan: bool) -> ColumnElement[int] | InstrumentedAttribute[int]:
    """``edges.map_id``; with ``is_row_scan`` as ``map_id + 0``, which no index serves.

    The planner then joins from the other table (labels, runtime marks: few rows) to the edges
    by primary key, instead of from every edge of the map through the other table's index.
    """
    return EdgeRow.map_id + 0 if is_row_scan else EdgeRow.map_id


def label_states(
    s: Session, map_id: int, annotators: Sequence[str] | None, *, is_label_scan: bool = False
) -> dict[int, Traversability]:
    """Edge index -> the majority of the latest standing labels (see ``consensus.majority``).

    ``is_label_scan``: see :func:`latest_labels`.
    """
    latest = latest_labels(s, map_id, annotators, is_label_scan=is_label_scan)
    return majority({key: Traversability(row.state) for key, row in latest.items()})


def labelled_edge_indices(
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
