"""Recordings: adding or extending one (nodes, images, edges, visibility, samples), reading them."""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from topomap.errors import StoreError
from topomap.geometry.camera import CameraModel
from topomap.store.camera_json import camera_to_dict
from topomap.store.engine import Database, now_ns
from topomap.store.maps import get_or_create_map_row
from topomap.store.records import NewMap, RecordingInfo, RecordingWrite, SampleRecord
from topomap.store.schema import MapRow, NodeRow, RecordingRow, SampleRow
from topomap.store.writes import insert_graph, insert_samples, next_index

logger = logging.getLogger(__name__)


class RecordingRepository:
    """Recordings of maps and their 5 Hz samples; each write is one transaction."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def find_recording(self, sha256: str) -> RecordingInfo | None:
        """The recording with content hash ``sha256``, if it was ingested."""
        with self._db.read() as s:
            row = s.scalars(select(RecordingRow).where(RecordingRow.sha256 == sha256)).first()
            return None if row is None else recording_info(row)

    def recordings(self, map_id: int) -> list[RecordingInfo]:
        """Recordings of a map, in ingest order."""
        with self._db.read() as s:
            rows = s.scalars(
                select(RecordingRow).where(RecordingRow.map_id == map_id).order_by(RecordingRow.id)
            )
            return [recording_info(r) for r in rows]

    def add_recording(self, target: int | NewMap, write: RecordingWrite) -> RecordingInfo:
        """Add a recording's nodes, images, edges, visibility and samples in one transaction.

        Args:
            target: The map's id, or a :class:`NewMap` created in the same transaction (so a
                failed write leaves no empty map behind).
            write: Everything the recording adds.

        Raises:
            StoreError: the recording is already in the store, the map's existing nodes differ
                from ``write.built``, or the cameras differ from the map's.
        """
        with self._db.write() as s:
            if s.scalars(
                select(RecordingRow.id).where(RecordingRow.sha256 == write.sha256)
            ).first():
                raise StoreError(
                    f"recording {write.path} (sha256 {write.sha256[:12]}) is already in the store"
                )
            map_row = (
                get_or_create_map_row(s, target)
                if isinstance(target, NewMap)
                else s.get(MapRow, target)
            )
            if map_row is None:
                raise StoreError(f"no map with id {target}")
            rec = RecordingRow(
                map_id=map_row.id,
                sha256=write.sha256,
                path=write.path,
                format=write.format,
                summary_json=json.dumps(write.summary),
                created_ns=now_ns(),
            )
            s.add(rec)
            s.flush()
            self._append(s, map_row, rec, write)
            info = recording_info(rec)
        logger.info(
            "stored recording %s: %d new nodes, %d images, %d samples",
            write.path,
            write.built.topo.num_nodes - write.first_new_node,
            len(write.images),
            len(write.samples),
        )
        return info

    def extend_recording(self, recording_id: int, write: RecordingWrite) -> RecordingInfo:
        """Append more of a recording that is still being made (the explorer's live run).

        One transaction, like :meth:`add_recording`; ``write.summary`` replaces the stored one.

        Raises:
            StoreError: no such recording, or ``write`` does not continue the map.
        """
        with self._db.write() as s:
            rec = s.get(RecordingRow, recording_id)
            if rec is None:
                raise StoreError(f"no recording with id {recording_id}")
            map_row = s.get(MapRow, rec.map_id)
            assert map_row is not None  # foreign key
            rec.summary_json = json.dumps(write.summary)
            self._append(s, map_row, rec, write)
            return recording_info(rec)

    def _append(
        self, s: Session, map_row: MapRow, rec: RecordingRow, write: RecordingWrite
    ) -> None:
        """Write the nodes, images, edges, visibility and samples ``write`` adds to a map."""
        self._check_cameras(map_row, write.cameras)
        existing = next_index(s, NodeRow.idx, NodeRow.map_id == map_row.id)
        if existing != write.first_new_node:
            raise StoreError(
                f"map {map_row.name!r} has {existing} nodes but the write starts new nodes at "
                f"{write.first_new_node}; reload the map and rebuild"
            )
        insert_graph(s, map_row.id, rec.id, write.built, write.first_new_node, write.images)
        first_seq = next_index(s, SampleRow.seq, SampleRow.recording_id == rec.id)
        insert_samples(s, rec.id, write.samples, first_seq)
        logger.debug(
            "stored %s: %d new nodes, %d images, %d samples",
            write.path,
            write.built.topo.num_nodes - write.first_new_node,
            len(write.images),
            len(write.samples),
        )

    def _check_cameras(self, map_row: MapRow, cameras: Sequence[CameraModel]) -> None:
        stored = json.loads(map_row.cameras_json)
        given = [camera_to_dict(c) for c in cameras]
        if not stored:
            map_row.cameras_json = json.dumps(given)
        elif stored != json.loads(json.dumps(given)):
            raise StoreError(
                f"map {map_row.name!r} was built with cameras "
                f"{[c['name'] for c in stored]} of other intrinsics or extrinsics than "
                f"{[c.name for c in cameras]}; use another map"
            )

    def samples(self, recording_id: int) -> list[SampleRecord]:
        """The 5 Hz ticks of a recording, in time order."""
        with self._db.read() as s:
            rows = s.scalars(
                select(SampleRow)
                .where(SampleRow.recording_id == recording_id)
                .order_by(SampleRow.seq)
            )
            return [
                SampleRecord(
                    stamp_ns=r.stamp_ns,
                    position=np.array([r.x_m, r.y_m, r.z_m]),
                    orientation=np.array([r.qx, r.qy, r.qz, r.qw]),
                    cmd_v_mps=r.cmd_v_mps,
                    cmd_omega_radps=r.cmd_omega_radps,
                    meas_v_mps=r.meas_v_mps,
                    meas_omega_radps=r.meas_omega_radps,
                    image_stamps_ns={k: int(v) for k, v in json.loads(r.image_stamps_json).items()},
                )
                for r in rows
            ]


def recording_info(row: RecordingRow) -> RecordingInfo:
    """The recording of a row, as a topomap value."""
    return RecordingInfo(
        id=row.id,
        map_id=row.map_id,
        sha256=row.sha256,
        path=row.path,
        format=row.format,
        summary=json.loads(row.summary_json),
    )
