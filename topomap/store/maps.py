"""Maps, recordings, nodes, images and samples in the store."""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from topomap.errors import StoreError
from topomap.geometry.camera import CameraModel
from topomap.geometry.geodesy import GeoOrigin
from topomap.model import EdgeKind, NodeKind, TopoMap, Traversability, Visibility
from topomap.robot_config import RobotConfig, parse_robot_config, robot_config_to_dict
from topomap.store.camera_json import camera_from_dict, camera_to_dict
from topomap.store.engine import StoreBase, now_ns
from topomap.store.records import (
    ImageRecord,
    MapInfo,
    NewMap,
    RecordingInfo,
    RecordingWrite,
    SampleRecord,
)
from topomap.store.schema import (
    EdgeRow,
    ImageBlobRow,
    ImageRow,
    MapRow,
    NodeRow,
    RecordingRow,
    SampleRow,
    SiteRow,
    VisibilityRow,
)
from topomap.store.writes import camera_names, insert_graph, insert_samples

if TYPE_CHECKING:
    from topomap.graph import BuiltMap


logger = logging.getLogger(__name__)


class MapStore(StoreBase):
    """Writes and reads maps as built: nodes, edges, images, visibility, samples."""

    def get_or_create_map(
        self, site: str, name: str, origin: GeoOrigin, robot: RobotConfig
    ) -> MapInfo:
        """The map ``name`` of ``site``, created with ``origin`` and ``robot`` if absent.

        Raises:
            StoreError: the map exists in another site or for another robot.
        """
        with self._write() as s:
            return self._map_info(s, self._get_or_create_map(s, NewMap(site, name, origin, robot)))

    def _get_or_create_map(self, s: Session, new: NewMap) -> MapRow:
        row = s.scalars(select(MapRow).where(MapRow.name == new.name)).one_or_none()
        if row is None:
            site_row = s.scalars(select(SiteRow).where(SiteRow.name == new.site)).one_or_none()
            if site_row is None:
                site_row = SiteRow(name=new.site, created_ns=now_ns())
                s.add(site_row)
                s.flush()
            row = MapRow(
                site_id=site_row.id,
                name=new.name,
                origin_lat_deg=new.origin.lat_deg,
                origin_lon_deg=new.origin.lon_deg,
                origin_alt_m=new.origin.alt_m,
                robot_json=json.dumps(robot_config_to_dict(new.robot)),
                cameras_json="[]",
                created_ns=now_ns(),
            )
            s.add(row)
            s.flush()
            logger.info("created map %r in site %r", new.name, new.site)
        site = s.get(SiteRow, row.site_id)
        robot_name = json.loads(row.robot_json)["name"]
        if site is None or site.name != new.site:
            found = site.name if site is not None else None
            raise StoreError(f"map {new.name!r} belongs to site {found!r}, not {new.site!r}")
        if robot_name != new.robot.name:
            raise StoreError(
                f"map {new.name!r} was made with robot {robot_name!r}, not {new.robot.name!r}"
            )
        return row

    def _map_info(self, s: Session, row: MapRow) -> MapInfo:
        site = s.get(SiteRow, row.site_id)
        assert site is not None  # foreign key
        cameras = tuple(camera_from_dict(c) for c in json.loads(row.cameras_json))
        return MapInfo(
            id=row.id,
            site=site.name,
            name=row.name,
            origin=GeoOrigin(row.origin_lat_deg, row.origin_lon_deg, row.origin_alt_m),
            robot=parse_robot_config(json.loads(row.robot_json)),
            cameras=cameras,
        )

    def get_map(self, name: str) -> MapInfo:
        """The map called ``name``.

        Raises:
            StoreError: no such map; the message lists the maps present.
        """
        with self._read() as s:
            row = s.scalars(select(MapRow).where(MapRow.name == name)).one_or_none()
            if row is None:
                names = sorted(s.scalars(select(MapRow.name)))
                raise StoreError(f"no map {name!r} in {self.target}; maps present: {names}")
            return self._map_info(s, row)

    def list_maps(self) -> list[MapInfo]:
        """All maps, by name."""
        with self._read() as s:
            return [self._map_info(s, r) for r in s.scalars(select(MapRow).order_by(MapRow.name))]

    def find_recording(self, sha256: str) -> RecordingInfo | None:
        """The recording with content hash ``sha256``, if it was ingested."""
        with self._read() as s:
            row = s.scalars(select(RecordingRow).where(RecordingRow.sha256 == sha256)).first()
            return None if row is None else self._recording_info(row)

    @staticmethod
    def _recording_info(row: RecordingRow) -> RecordingInfo:
        return RecordingInfo(
            id=row.id,
            map_id=row.map_id,
            sha256=row.sha256,
            path=row.path,
            format=row.format,
            summary=json.loads(row.summary_json),
        )

    def recordings(self, map_id: int) -> list[RecordingInfo]:
        """Recordings of a map, in ingest order."""
        with self._read() as s:
            rows = s.scalars(
                select(RecordingRow).where(RecordingRow.map_id == map_id).order_by(RecordingRow.id)
            )
            return [self._recording_info(r) for r in rows]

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
        with self._write() as s:
            if s.scalars(
                select(RecordingRow.id).where(RecordingRow.sha256 == write.sha256)
            ).first():
                raise StoreError(
                    f"recording {write.path} (sha256 {write.sha256[:12]}) is already in the store"
                )
            map_row = (
                self._get_or_create_map(s, target)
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
            info = self._recording_info(rec)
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
        with self._write() as s:
            rec = s.get(RecordingRow, recording_id)
            if rec is None:
                raise StoreError(f"no recording with id {recording_id}")
            map_row = s.get(MapRow, rec.map_id)
            assert map_row is not None  # foreign key
            rec.summary_json = json.dumps(write.summary)
            self._append(s, map_row, rec, write)
            return self._recording_info(rec)

    def _append(
        self, s: Session, map_row: MapRow, rec: RecordingRow, write: RecordingWrite
    ) -> None:
        """Write the nodes, images, edges, visibility and samples ``write`` adds to a map."""
        self._check_cameras(map_row, write.cameras)
        existing = s.scalar(select(func.count()).where(NodeRow.map_id == map_row.id)) or 0
        if existing != write.first_new_node:
            raise StoreError(
                f"map {map_row.name!r} has {existing} nodes but the write starts new nodes at "
                f"{write.first_new_node}; reload the map and rebuild"
            )
        insert_graph(s, map_row.id, rec.id, write.built, write.first_new_node, write.images)
        first_seq = s.scalar(select(func.count()).where(SampleRow.recording_id == rec.id)) or 0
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
        with self._read() as s:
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

    def _load_topo(self, s: Session, map_id: int) -> TopoMap:
        kind_codes = {k.value: k.code for k in NodeKind}
        nodes = s.execute(
            select(
                NodeRow.idx,
                NodeRow.kind,
                NodeRow.x_m,
                NodeRow.y_m,
                NodeRow.z_m,
                NodeRow.qx,
                NodeRow.qy,
                NodeRow.qz,
                NodeRow.qw,
                NodeRow.stamp_ns,
            )
            .where(NodeRow.map_id == map_id)
            .order_by(NodeRow.idx)
        ).all()
        n = len(nodes)
        if n:
            cols = list(zip(*nodes, strict=True))
            if not np.array_equal(np.asarray(cols[0]), np.arange(n)):
                raise StoreError(f"map id {map_id}: node indices are not 0..{n - 1}")
            positions = np.array(cols[2:5], dtype=np.float64).T
            orientations = np.array(cols[5:9], dtype=np.float64).T
            node_kinds = np.array([kind_codes[k] for k in cols[1]], dtype=np.int8)
            stamps = np.array(cols[9], dtype=np.int64)
        else:
            positions, orientations = np.zeros((0, 3)), np.zeros((0, 4))
            node_kinds, stamps = np.zeros(0, np.int8), np.zeros(0, np.int64)
        edge_kind_codes = {k.value: k.code for k in EdgeKind}
        state_codes = {t.value: t.code for t in Traversability}
        vis_codes = {v.value: v.code for v in Visibility}
        edges = s.execute(
            select(EdgeRow.a_idx, EdgeRow.b_idx, EdgeRow.kind, EdgeRow.state, EdgeRow.visibility)
            .where(EdgeRow.map_id == map_id)
            .order_by(EdgeRow.idx)
        ).all()
        if edges:
            a, b, kinds, states, vis = zip(*edges, strict=True)
            edge_array = np.stack([np.array(a), np.array(b)], axis=1).astype(np.int64)
            edge_kinds = np.array([edge_kind_codes[k] for k in kinds], np.int8)
            edge_states = np.array([state_codes[t] for t in states], np.int8)
            edge_vis = np.array([vis_codes[v] for v in vis], np.int8)
        else:
            edge_array = np.zeros((0, 2), np.int64)
            edge_kinds = edge_states = edge_vis = np.zeros(0, np.int8)
        return TopoMap(
            positions=positions,
            orientations=orientations,
            node_kinds=node_kinds,
            stamps_ns=stamps,
            edges=edge_array,
            edge_kinds=edge_kinds,
            edge_states=edge_states,
            edge_visibility=edge_vis,
        )

    def load_built(self, map_id: int) -> BuiltMap | None:
        """The map as built (edge states as built or imported) with its visibility table.

        Returns None for a map without nodes.
        """
        from topomap.graph import BuiltMap, VisibilityTable

        with self._read() as s:
            topo = self._load_topo(s, map_id)
            if topo.num_nodes == 0:
                return None
            rows = s.execute(
                select(
                    VisibilityRow.viewer_idx,
                    VisibilityRow.camera_idx,
                    VisibilityRow.target_idx,
                    VisibilityRow.u_px,
                    VisibilityRow.v_px,
                )
                .where(VisibilityRow.map_id == map_id)
                .order_by(VisibilityRow.id)
            ).all()
        if rows:
            cols = list(zip(*rows, strict=True))
            table = VisibilityTable(
                viewer=np.array(cols[0], np.int64),
                camera=np.array(cols[1], np.int64),
                target=np.array(cols[2], np.int64),
                pixel=np.stack([np.array(cols[3]), np.array(cols[4])], axis=1).astype(np.float64),
            )
        else:
            table = VisibilityTable.empty()
        return BuiltMap(topo=topo, visibility=table)

    def node_images(self, map_id: int, node_index: int) -> list[ImageRecord]:
        """The images of a visited node, in the map's camera order."""
        with self._read() as s:
            order = {name: i for i, name in enumerate(camera_names(s, map_id))}
            out = self._images(s, map_id, node_index, None)
        return sorted(out, key=lambda r: order.get(r.camera, len(order)))

    def image(self, map_id: int, node_index: int, camera: str) -> ImageRecord:
        """One image of a visited node.

        Raises:
            StoreError: the node has no image from ``camera``.
        """
        with self._read() as s:
            found = self._images(s, map_id, node_index, camera)
            if not found:
                have = [r.camera for r in self._images(s, map_id, node_index, None)]
                raise StoreError(
                    f"map id {map_id}: node {node_index} has no {camera!r} image; it has {have}"
                )
            return found[0]

    @staticmethod
    def _images(s: Session, map_id: int, node_index: int, camera: str | None) -> list[ImageRecord]:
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

    @staticmethod
    def _edge_ids_of(s: Session, map_id: int, indices: Sequence[int]) -> dict[int, int]:
        """Edge index -> database edge id, for just ``indices`` (absent ones left out)."""
        out: dict[int, int] = {}
        wanted = sorted(set(indices))
        for start in range(0, len(wanted), 500):
            chunk = wanted[start : start + 500]
            out.update(
                (int(idx), int(i))
                for i, idx in s.execute(
                    select(EdgeRow.id, EdgeRow.idx).where(
                        EdgeRow.map_id == map_id, EdgeRow.idx.in_(chunk)
                    )
                )
            )
        return out

    @staticmethod
    def _edge_ids(s: Session, map_id: int) -> dict[int, int]:
        """Database edge id -> edge index."""
        return {
            int(i): int(idx)
            for i, idx in s.execute(select(EdgeRow.id, EdgeRow.idx).where(EdgeRow.map_id == map_id))
        }
