"""Images of visited nodes: the compressed bytes as recorded, by node and camera."""

from __future__ import annotations

from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session

from topomap.errors import StoreError
from topomap.store.engine import Database
from topomap.store.records import ImageRecord
from topomap.store.schema import ImageBlobRow, ImageRow
from topomap.store.writes import camera_names


class ImageRepository:
    """Reads node images (they are written with their recording, see ``recordings``)."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def node_images(self, map_id: int, node_index: int) -> list[ImageRecord]:
        """The images of a visited node, in the map's camera order."""
        with self._db.read() as s:
            order = {name: i for i, name in enumerate(camera_names(s, map_id))}
            out = images_of(s, map_id, node_index, None)
        return sorted(out, key=lambda r: order.get(r.camera, len(order)))

    def image(self, map_id: int, node_index: int, camera: str) -> ImageRecord:
        """One image of a visited node.

        Raises:
            StoreError: the node has no image from ``camera``.
        """
        with self._db.read() as s:
            found = images_of(s, map_id, node_index, camera)
            if not found:
                have = [r.camera for r in images_of(s, map_id, node_index, None)]
                raise StoreError(
                    f"map id {map_id}: node {node_index} has no {camera!r} image; it has {have}"
                )
            return found[0]


def images_of(s: Session, map_id: int, node_index: int, camera: str | None) -> list[ImageRecord]:
    """The images of a node (from ``camera`` only, if given), bytes read from blob or file."""
    query = (
        select(ImageRow, ImageBlobRow.data)
        .join(ImageBlobRow, ImageBlobRow.sha256 == ImageRow.blob_sha256, isouter=True)
        .where(ImageRow.map_id == map_id, ImageRow.node_idx == node_index)
    )
    if camera is not None:
        query = query.where(ImageRow.camera == camera)
    out = []
    for row, data in s.execute(query).all():
        payload = data if data is not None else Path(str(row.path)).read_bytes()
        out.append(
            ImageRecord(
                node_index=row.node_idx,
                camera=row.camera,
                stamp_ns=row.stamp_ns,
                data=payload,
                encoding=row.encoding,
                width=row.width,
                height=row.height,
            )
        )
    return out
