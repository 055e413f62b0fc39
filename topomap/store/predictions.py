"""Trained models and their edge- and image-level predictions."""

from __future__ import annotations

import json
from collections.abc import Collection, Iterator, Mapping, Sequence

from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from topomap.errors import StoreError
from topomap.store.edges import IN_CHUNK, edge_ids_of, edge_indices, image_ids_of
from topomap.store.engine import Database, now_ns
from topomap.store.records import ModelInfo
from topomap.store.schema import (
    EdgeRow,
    ImageRow,
    ModelRow,
    PredictionRow,
)
from topomap.store.writes import bulk_insert

MODEL_KINDS = ("trav", "bc")


class PredictionRepository:
    """Trained models and their edge- and image-level predictions."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def register_model(
        self,
        name: str,
        kind: str,
        path: str,
        config: Mapping[str, object],
        label_snapshot_id: int | None = None,
        parent: str | None = None,
    ) -> int:
        """Record a trained model (idempotent by name: a known name keeps its row); its id.

        Args:
            name: Unique model name.
            kind: One of :data:`MODEL_KINDS`.
            path: Its checkpoint folder.
            config: The checkpoint's config (JSON-ready).
            label_snapshot_id: The label snapshot it was trained on, if from this store.
            parent: The model it was fine-tuned from: its name in the store, or its path.
        """
        if kind not in MODEL_KINDS:
            raise StoreError(f"model kind {kind!r} is not one of {list(MODEL_KINDS)}")
        with self._db.write() as s:
            row = s.scalars(select(ModelRow).where(ModelRow.name == name)).one_or_none()
            if row is None:
                row = ModelRow(
                    name=name,
                    kind=kind,
                    path=path,
                    config_json=json.dumps(dict(config)),
                    label_snapshot_id=label_snapshot_id,
                    parent=parent,
                    created_ns=now_ns(),
                )
                s.add(row)
                s.flush()
            return row.id

    def list_models(self) -> list[ModelInfo]:
        """Every registered model, oldest first."""
        with self._db.read() as s:
            return [_model_info(row) for row in s.scalars(select(ModelRow).order_by(ModelRow.id))]

    def get_model(self, name: str) -> ModelInfo:
        """The registered model of that name.

        Raises:
            StoreError: no model of that name; the message lists the models present.
        """
        with self._db.read() as s:
            row = s.get(ModelRow, model_id_of(s, name))
            assert row is not None  # model_id_of found it in this transaction
            return _model_info(row)

    def add_predictions(
        self,
        map_id: int,
        model: str,
        edge_probabilities: Mapping[int, float],
        image_probabilities: Sequence[tuple[int, str, int, float]] = (),
        *,
        is_update: bool = False,
    ) -> None:
        """Replace ``model``'s predictions on a map, or with ``is_update`` only those given.

        Args:
            map_id: The map.
            model: A registered model name.
            edge_probabilities: Edge index -> probability that the edge is traversable.
            image_probabilities: (viewer node index, camera, target node index, probability)
                for image-level predictions (paper Definition 1).
            is_update: Keep the model's other predictions on the map and replace only those of
                the given edges and (image, target) pairs (the explorer adds a node at a time).
        """
        with self._db.write() as s:
            model_id = model_id_of(s, model)
            by_idx = (
                edge_ids_of(s, map_id, list(edge_probabilities))
                if is_update
                else {idx: i for i, idx in edge_indices(s, map_id).items()}
            )
            images = image_ids_of(
                s, map_id, {int(v) for v, _, _, _ in image_probabilities} if is_update else None
            )
            if is_update:
                s.execute(
                    delete(PredictionRow).where(
                        PredictionRow.model_id == model_id,
                        PredictionRow.edge_id.in_(list(by_idx.values())),
                    )
                )
                _delete_image_predictions(s, model_id, images, image_probabilities)
            else:
                s.execute(
                    delete(PredictionRow).where(
                        PredictionRow.model_id == model_id,
                        PredictionRow.edge_id.in_(list(by_idx.values()))
                        | PredictionRow.image_id.in_(list(images.values())),
                    )
                )
            now = now_ns()
            rows: list[dict[str, object]] = []
            for edge_index, probability in edge_probabilities.items():
                if edge_index not in by_idx:
                    raise StoreError(f"map id {map_id} has no edge {edge_index}")
                rows.append(
                    {
                        "model_id": model_id,
                        "edge_id": by_idx[edge_index],
                        "image_id": None,
                        "target_idx": None,
                        "probability": float(probability),
                        "created_ns": now,
                    }
                )
            for viewer, camera, target, probability in image_probabilities:
                image_id = images.get((viewer, camera))
                if image_id is None:
                    raise StoreError(f"map id {map_id}: node {viewer} has no {camera!r} image")
                rows.append(
                    {
                        "model_id": model_id,
                        "edge_id": None,
                        "image_id": image_id,
                        "target_idx": target,
                        "probability": float(probability),
                        "created_ns": now,
                    }
                )
            bulk_insert(s, PredictionRow, rows)

    def edge_predictions(self, map_id: int, model: str) -> dict[int, float]:
        """Edge index -> ``model``'s probability that the edge is traversable."""
        with self._db.read() as s:
            model_id = model_id_of(s, model)
            return {
                int(idx): float(p)
                for idx, p in s.execute(
                    select(EdgeRow.idx, PredictionRow.probability)
                    .join(EdgeRow, EdgeRow.id == PredictionRow.edge_id)
                    .where(PredictionRow.model_id == model_id, EdgeRow.map_id == map_id)
                )
            }

    def image_predictions(
        self, map_id: int, model: str, viewers: Collection[int] | None = None
    ) -> list[tuple[int, str, int, float]]:
        """(viewer node, camera, target node, probability) rows of ``model`` on a map.

        Args:
            map_id: The map.
            model: A registered model name.
            viewers: Only the images of these nodes (default: every node's), e.g. an edge's
                two ends, as the labeling app shows them.
        """
        with self._db.read() as s:
            model_id = model_id_of(s, model)
            query = (
                select(
                    ImageRow.node_idx,
                    ImageRow.camera,
                    PredictionRow.target_idx,
                    PredictionRow.probability,
                )
                .join(ImageRow, ImageRow.id == PredictionRow.image_id)
                .where(PredictionRow.model_id == model_id, ImageRow.map_id == map_id)
                .order_by(PredictionRow.id)
            )
            if viewers is not None:
                query = query.where(ImageRow.node_idx.in_([int(v) for v in viewers]))
            return [
                (int(node), str(camera), int(target or 0), float(p))
                for node, camera, target, p in s.execute(query)
            ]


def _delete_image_predictions(
    s: Session,
    model_id: int,
    images: Mapping[tuple[int, str], int],
    image_probabilities: Sequence[tuple[int, str, int, float]],
) -> None:
    """Delete ``model_id``'s rows of the (image, target) pairs of ``image_probabilities``.

    One query for the pairs' images (through the (model, image) index) rather than one DELETE
    per pair; a pair whose image is missing has no rows.
    """
    pairs = {
        (images[(viewer, camera)], target)
        for viewer, camera, target, _ in image_probabilities
        if (viewer, camera) in images
    }
    image_ids = sorted({image_id for image_id, _ in pairs})
    doomed: list[int] = []
    for start in range(0, len(image_ids), IN_CHUNK):
        chunk = image_ids[start : start + IN_CHUNK]
        doomed.extend(
            int(row_id)
            for row_id, image_id, target in s.execute(
                select(PredictionRow.id, PredictionRow.image_id, PredictionRow.target_idx).where(
                    PredictionRow.model_id == model_id, PredictionRow.image_id.in_(chunk)
                )
            )
            if (image_id, target) in pairs
        )
    for start in range(0, len(doomed), IN_CHUNK):
        s.execute(
            delete(PredictionRow).where(PredictionRow.id.in_(doomed[start : start + IN_CHUNK]))
        )


def _model_info(row: ModelRow) -> ModelInfo:
    config = json.loads(row.config_json or "{}")
    return ModelInfo(
        name=row.name,
        kind=row.kind,
        path=row.path,
        parent=row.parent,
        label_snapshot_id=row.label_snapshot_id,
        config=config if isinstance(config, dict) else {},
        created_ns=row.created_ns,
    )


def model_id_of(s: Session, model: str) -> int:
    """The database id of a registered model.

    Raises:
        StoreError: no model of that name; the message lists the models present.
    """
    model_id = s.scalar(select(ModelRow.id).where(ModelRow.name == model))
    if model_id is None:
        names = sorted(s.scalars(select(ModelRow.name)))
        raise StoreError(f"no model {model!r} in the store; models: {names}")
    return int(model_id)


def edge_prediction_rows(s: Session, map_id: int, model_id: int) -> Iterator[tuple[int, float]]:
    """(edge index, probability) of a model's edge-level predictions on a map, oldest first."""
    for idx, probability in s.execute(
        select(EdgeRow.idx, PredictionRow.probability)
        .join(EdgeRow, EdgeRow.id == PredictionRow.edge_id)
        .where(PredictionRow.model_id == model_id, EdgeRow.map_id == map_id)
        .order_by(PredictionRow.id)
    ):
        yield int(idx), float(probability)
