"""A map that is still growing, read again at each replan from only what changed since.

:meth:`Store.load_map <topomap.store.Store.load_map>` reads every node, edge and prediction of
a map: O(map) per call, which the explorer's replan at every node cannot afford at 10^4 nodes.
:func:`refresh_live_map` returns the same :class:`~topomap.model.TopoMap` from a previous
:class:`LiveMap` and the rows added since: the nodes and edges after the previous ones (both
are append-only), the prediction rows with a higher id than any it had read, and all the
map's labels and runtime marks (few: a person's or a run's failures; they are found by
walking the store's labels and marks, not the map's edges, so their cost is that of every
label and mark in the store). Edge states are then
resolved again over the whole map with numpy, by the rule of ``load_map``.

Predictions can also be deleted without a replacement (``add_predictions`` without
``is_update`` replaces a model's predictions on a map by fewer): the model's count of
edge-level rows is checked against the rows read, and any mismatch, or new rows of the model
on another map, falls back to a full read, as does a previous read of another map, model,
threshold or set of annotators. On PostgreSQL a prediction written by a transaction that
commits after a later-started one has been read may be missed (ids are not assigned in commit
order there); SQLite serialises writers, so there the result is always ``load_map``'s.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from topomap.model import EdgeKind, TopoMap, Traversability
from topomap.store.engine import Database
from topomap.store.labels import label_states
from topomap.store.maps import load_topo
from topomap.store.marks import runtime_mark_states
from topomap.store.predictions import model_id_of
from topomap.store.schema import EdgeRow, PredictionRow

CodeArray = npt.NDArray[np.int8]
FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, slots=True, eq=False)
class LiveMap:
    """A map with resolved edge states, and what the next :func:`refresh_live_map` needs."""

    topo: TopoMap
    """The map exactly as :meth:`Store.load_map <topomap.store.Store.load_map>` gives it."""
    map_id: int
    model: str | None
    threshold: float
    annotators: tuple[str, ...] | None
    built_states: CodeArray
    """(E,) edge states as built or imported."""
    probability: FloatArray
    """(E,) the model's latest edge-level probability (0 where ``is_predicted`` is False)."""
    is_predicted: BoolArray
    """(E,) whether the model has an edge-level prediction for the edge."""
    last_prediction_id: int
    """The highest prediction row id in the store when read (0 for none)."""
    model_predictions: int
    """The model's edge-level prediction rows, over every map, when read."""


class LiveMapRepository:
    """Incremental reads of a growing map (one read transaction each)."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def refresh_map(
        self,
        map_id: int,
        previous: LiveMap | None,
        *,
        annotators: Sequence[str] | None,
        model: str | None,
        threshold: float,
    ) -> LiveMap:
        """See :func:`refresh_live_map`."""
        with self._db.read() as s:
            return refresh_live_map(
                s, map_id, previous, annotators=annotators, model=model, threshold=threshold
            )


def refresh_live_map(
    s: Session,
    map_id: int,
    previous: LiveMap | None,
    *,
    annotators: Sequence[str] | None,
    model: str | None,
    threshold: float,
) -> LiveMap:
    """The map as ``load_map`` resolves it, read incrementally from ``previous`` when it can.

    Raises:
        StoreError: no model of that name.
    """
    model_id = model_id_of(s, model) if model is not None else None
    wanted = None if annotators is None else tuple(annotators)
    if (
        previous is None
        or previous.map_id != map_id
        or previous.model != model
        or previous.threshold != threshold
        or previous.annotators != wanted
    ):
        return _full_read(s, map_id, model_id, model, threshold, wanted)
    topo = load_topo(s, map_id, previous.topo.with_edge_states(previous.built_states))
    added = topo.num_edges - len(previous.built_states)
    probability = np.concatenate([previous.probability, np.zeros(added)])
    is_predicted = np.concatenate([previous.is_predicted, np.zeros(added, dtype=bool)])
    last_id = _last_prediction_id(s)
    count = 0
    if model_id is not None:
        count = _model_prediction_count(s, model_id)
        replaced: set[int] = set()
        rows = 0
        for idx, p, row_map in _predictions_after(s, model_id, previous.last_prediction_id):
            if row_map != map_id:
                return _full_read(s, map_id, model_id, model, threshold, wanted)
            if idx < len(previous.is_predicted) and previous.is_predicted[idx]:
                replaced.add(idx)
            probability[idx] = p
            is_predicted[idx] = True
            rows += 1
        if previous.model_predictions + rows - len(replaced) != count:
            return _full_read(s, map_id, model_id, model, threshold, wanted)
    return _resolved(
        s, map_id, topo, probability, is_predicted, last_id, count, model, threshold, wanted
    )


def _full_read(
    s: Session,
    map_id: int,
    model_id: int | None,
    model: str | None,
    threshold: float,
    annotators: tuple[str, ...] | None,
) -> LiveMap:
    """Every row of the map, as ``load_map`` reads it."""
    last_id = _last_prediction_id(s)
    topo = load_topo(s, map_id)
    probability = np.zeros(topo.num_edges)
    is_predicted = np.zeros(topo.num_edges, dtype=bool)
    count = 0
    if model_id is not None:
        count = _model_prediction_count(s, model_id)
        for idx, p, _ in _predictions_after(s, model_id, 0, map_id):
            probability[idx] = p
            is_predicted[idx] = True
    return _resolved(
        s, map_id, topo, probability, is_predicted, last_id, count, model, threshold, annotators
    )


def _resolved(
    s: Session,
    map_id: int,
    topo: TopoMap,
    probability: FloatArray,
    is_predicted: BoolArray,
    last_id: int,
    count: int,
    model: str | None,
    threshold: float,
    annotators: tuple[str, ...] | None,
) -> LiveMap:
    """Resolve the edge states (``load_map``'s rule) over ``topo``'s as-built states."""
    built = topo.edge_states
    states = built.copy()
    is_open = topo.edge_kinds != EdgeKind.DRIVEN.code
    predicted = is_predicted & is_open
    states[predicted] = np.where(
        probability[predicted] >= threshold,
        Traversability.TRAVERSABLE.code,
        Traversability.UNTRAVERSABLE.code,
    )
    for idx, state in label_states(s, map_id, annotators, is_label_scan=True).items():
        if is_open[idx]:
            states[idx] = state.code
    for idx, mark in runtime_mark_states(s, map_id, is_mark_scan=True):
        states[idx] = mark.code
    return LiveMap(
        topo=topo.with_edge_states(states),
        map_id=map_id,
        model=model,
        threshold=threshold,
        annotators=annotators,
        built_states=built,
        probability=probability,
        is_predicted=is_predicted,
        last_prediction_id=last_id,
        model_predictions=count,
    )


def _last_prediction_id(s: Session) -> int:
    return int(s.scalar(select(func.max(PredictionRow.id))) or 0)


def _model_prediction_count(s: Session, model_id: int) -> int:
    """The model's edge-level prediction rows over every map (a count over its index)."""
    return int(
        s.scalar(
            select(func.count()).where(
                PredictionRow.model_id == model_id, PredictionRow.edge_id.is_not(None)
            )
        )
        or 0
    )


def _predictions_after(
    s: Session, model_id: int, after_id: int, map_id: int | None = None
) -> list[tuple[int, float, int]]:
    """(edge index, probability, map id) of the model's edge rows with id > ``after_id``.

    Oldest first, so that the latest of an edge's rows wins. Without ``map_id`` the rows are
    found by id range (the primary key), and the model is filtered here.
    """
    query = (
        select(EdgeRow.idx, PredictionRow.probability, EdgeRow.map_id, PredictionRow.model_id)
        .join(EdgeRow, EdgeRow.id == PredictionRow.edge_id)
        .where(PredictionRow.id > after_id)
        .order_by(PredictionRow.id)
    )
    if map_id is not None:
        query = query.where(PredictionRow.model_id == model_id, EdgeRow.map_id == map_id)
    return [
        (int(idx), float(p), int(row_map))
        for idx, p, row_map, row_model in s.execute(query)
        if row_model == model_id
    ]
