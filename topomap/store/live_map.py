"""A map that is still growing, read again at each replan from only what changed since.

:meth:`Store.load_map <topomap.store.Store.load_map>` reads every node, edge and prediction of
a map: O(map) per call, which the explorer's replan at every node cannot afford at 10^4 nodes.
:func:`refresh_live_map` returns the same :class:`~topomap.model.TopoMap` from a previous
:class:`LiveMap` and the rows added since: the nodes and edges after the previous ones (both
are append-only), the prediction rows with a higher id than any it had read, and all the
map's labels and runtime marks (few: a person's or a run's failures; they are found by
walking the store's labels and marks, not the map's edges, so their cost is that of every
label and mark in the store). Edge states are then resolved again over the whole map with
numpy, by the rule of ``load_map``.

Predictions can also be deleted without a replacement (``add_predictions`` without
``is_update`` replaces a model's predictions on a map by fewer): such a replacement deletes
every row of the model on the map, so the read keeps one of them (:attr:`LiveMap.witness_id`)
and reads the whole map again when it is gone; so it does for a previous read of another map,
model, threshold or set of annotators. On PostgreSQL a prediction written by a transaction
that commits after a later-started one has been read may be missed (ids are not assigned in
commit order there); SQLite serialises writers, so there the result is always ``load_map``'s.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from topomap.model import TopoMap
from topomap.store.engine import Database
from topomap.store.labels import label_states
from topomap.store.maps import load_topo, resolve_states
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
    built: TopoMap
    """The same map with its edge states as built or imported."""
    map_id: int
    model: str | None
    threshold: float
    annotators: tuple[str, ...] | None
    probability: FloatArray
    """(E,) the model's latest edge-level probability (0 where ``is_predicted`` is False)."""
    is_predicted: BoolArray
    """(E,) whether the model has an edge-level prediction for the edge."""
    last_prediction_id: int
    """The highest prediction row id in the store when read (0 for none)."""
    witness_id: int
    """The newest of the model's edge-level rows on the map when read (0 for none). Only
    ``add_predictions`` deletes predictions: with ``is_update`` it writes a new row for every
    edge whose row it deletes, and without, it deletes every row of the model on the map, this
    one too. While this row stands, every deletion since the read came with a new row."""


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
    built = load_topo(s, map_id, previous.built)
    added = built.num_edges - previous.built.num_edges
    probability = np.concatenate([previous.probability, np.zeros(added)])
    is_predicted = np.concatenate([previous.is_predicted, np.zeros(added, dtype=bool)])
    last_id = _last_prediction_id(s)
    witness = previous.witness_id
    if model_id is not None:
        if witness and s.get(PredictionRow, witness) is None:
            return _full_read(s, map_id, model_id, model, threshold, wanted)
        after = previous.last_prediction_id
        witness = _read_predictions(s, model_id, after, map_id, probability, is_predicted, witness)
    return _resolved(
        s, map_id, built, probability, is_predicted, last_id, witness, model, threshold, wanted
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
    built = load_topo(s, map_id)
    probability = np.zeros(built.num_edges)
    is_predicted = np.zeros(built.num_edges, dtype=bool)
    witness = 0
    if model_id is not None:
        witness = _read_predictions(s, model_id, 0, map_id, probability, is_predicted, witness)
    return _resolved(
        s, map_id, built, probability, is_predicted, last_id, witness, model, threshold, annotators
    )


def _resolved(
    s: Session,
    map_id: int,
    built: TopoMap,
    probability: FloatArray,
    is_predicted: BoolArray,
    last_id: int,
    witness_id: int,
    model: str | None,
    threshold: float,
    annotators: tuple[str, ...] | None,
) -> LiveMap:
    """Resolve the edge states (``load_map``'s rule) over ``built``'s as-built states."""
    states = resolve_states(
        built,
        probability,
        is_predicted,
        threshold,
        label_states(s, map_id, annotators, is_label_scan=True),
        runtime_mark_states(s, map_id, is_mark_scan=True),
    )
    return LiveMap(
        topo=built.with_edge_states(states),
        built=built,
        map_id=map_id,
        model=model,
        threshold=threshold,
        annotators=annotators,
        probability=probability,
        is_predicted=is_predicted,
        last_prediction_id=last_id,
        witness_id=witness_id,
    )


def _read_predictions(
    s: Session,
    model_id: int,
    after_id: int,
    map_id: int,
    probability: FloatArray,
    is_predicted: BoolArray,
    witness_id: int,
) -> int:
    """Write the model's predictions with ids above ``after_id`` into the two arrays (in place).

    Returns the id of the last row read, the new witness; ``witness_id`` when none was read.
    """
    for idx, p, row_id in _predictions_after(s, model_id, after_id, map_id):
        probability[idx] = p
        is_predicted[idx] = True
        witness_id = row_id
    return witness_id


def _last_prediction_id(s: Session) -> int:
    return int(s.scalar(select(func.max(PredictionRow.id))) or 0)


def _predictions_after(
    s: Session, model_id: int, after_id: int, map_id: int
) -> list[tuple[int, float, int]]:
    """(edge index, probability, row id) of the model's edge rows on the map with id > ``after_id``.

    Oldest first, so that the latest of an edge's rows wins. The rows are found by id range
    (the primary key) when ``after_id`` is given, and the model and map filtered here; the
    whole map's through the map's edges otherwise.
    """
    query = (
        select(
            EdgeRow.idx, PredictionRow.probability, PredictionRow.id, EdgeRow.map_id,
            PredictionRow.model_id,
        )
        .join(EdgeRow, EdgeRow.id == PredictionRow.edge_id)
        .where(PredictionRow.id > after_id)
        .order_by(PredictionRow.id)
    )  # fmt: skip
    if after_id == 0:
        query = query.where(PredictionRow.model_id == model_id, EdgeRow.map_id == map_id)
    return [
        (int(idx), float(p), int(row_id))
        for idx, p, row_id, row_map, row_model in s.execute(query)
        if row_model == model_id and row_map == map_id
    ]
