"""Image-level labels (Definition 1): a verdict per (edge, image of an end that sees the other)."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import and_, select, tuple_

from topomap.errors import StoreError
from topomap.model import Traversability
from topomap.store.edges import edge_ids_of
from topomap.store.engine import Database, now_ns
from topomap.store.records import ImageLabelRecord, StoredImageLabel
from topomap.store.schema import EdgeRow, ImageLabelRow, ImageRow, LabelSnapshotRow


class ImageLabelRepository:
    """Image-level labels, kept apart from the edge labels that decide an edge's state.

    An edge label says whether the robot can drive from one end to the other; an image label
    says whether that is visible in one particular image (the simulator's oracle knows; a human
    may mark a view as blocked). Training data takes an image's own label where there is one and
    the edge's otherwise. A label snapshot covers the image labels created up to its time.
    """

    def __init__(self, db: Database) -> None:
        self._db = db

    def add_image_labels(self, map_id: int, labels: Sequence[ImageLabelRecord]) -> list[int]:
        """Store image-level labels of a map's edges; returns their ids.

        Raises:
            StoreError: an edge index or a (node, camera) image is not in the map, or the
                image's node is not an end of the edge.
        """
        with self._db.write() as s:
            by_idx = edge_ids_of(s, map_id, [label.edge_index for label in labels])
            ends = {
                int(i): (int(a), int(b))
                for i, a, b in s.execute(
                    select(EdgeRow.id, EdgeRow.a_idx, EdgeRow.b_idx).where(
                        EdgeRow.id.in_(list(by_idx.values()))
                    )
                )
            }
            wanted = sorted({(label.viewer_index, label.camera) for label in labels})
            images: dict[tuple[int, str], int] = {}
            for start in range(0, len(wanted), 400):
                chunk = wanted[start : start + 400]
                images.update(
                    ((int(node), str(camera)), int(i))
                    for i, node, camera in s.execute(
                        select(ImageRow.id, ImageRow.node_idx, ImageRow.camera).where(
                            ImageRow.map_id == map_id,
                            tuple_(ImageRow.node_idx, ImageRow.camera).in_(chunk),
                        )
                    )
                )
            now = now_ns()
            rows = []
            for label in labels:
                edge_id = by_idx.get(label.edge_index)
                if edge_id is None:
                    raise StoreError(f"map id {map_id} has no edge {label.edge_index}")
                image_id = images.get((label.viewer_index, label.camera))
                if image_id is None:
                    raise StoreError(
                        f"map id {map_id} has no image of node {label.viewer_index} from camera "
                        f"{label.camera!r}"
                    )
                if label.viewer_index not in ends[edge_id]:
                    raise StoreError(
                        f"node {label.viewer_index} is not an end of edge {label.edge_index} "
                        f"{ends[edge_id]} in map id {map_id}"
                    )
                rows.append(
                    ImageLabelRow(
                        edge_id=edge_id,
                        image_id=image_id,
                        state=label.state.value,
                        annotator=label.annotator,
                        created_ns=now,
                    )
                )
            s.add_all(rows)
            s.flush()
            return [r.id for r in rows]

    def image_labels(
        self, map_id: int, *, snapshot_id: int | None = None
    ) -> list[StoredImageLabel]:
        """The map's image-level labels, oldest first (those made by a snapshot's time)."""
        with self._db.read() as s:
            query = (
                select(ImageLabelRow, EdgeRow.idx, ImageRow.node_idx, ImageRow.camera)
                .join(EdgeRow, EdgeRow.id == ImageLabelRow.edge_id)
                .join(ImageRow, ImageRow.id == ImageLabelRow.image_id)
                .where(and_(EdgeRow.map_id == map_id))
                .order_by(ImageLabelRow.id)
            )
            if snapshot_id is not None:
                snapshot = s.get(LabelSnapshotRow, snapshot_id)
                if snapshot is None:
                    raise StoreError(f"no label snapshot {snapshot_id}")
                query = query.where(ImageLabelRow.created_ns <= snapshot.created_ns)
            return [
                StoredImageLabel(
                    id=r.id,
                    edge_index=int(edge),
                    viewer_index=int(node),
                    camera=str(camera),
                    state=Traversability(r.state),
                    annotator=r.annotator,
                    created_ns=r.created_ns,
                )
                for r, edge, node, camera in s.execute(query)
            ]
