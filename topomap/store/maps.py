"""Maps: creating and finding them, and loading one as built or with resolved edge states."""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from sqlalchemy import select
from sqlalchemy.orm import Session

from topomap.errors import StoreError
from topomap.geometry.geodesy import GeoOrigin
from topomap.model import EdgeKind, NodeKind, TopoMap, Traversability, Visibility
from topomap.robot_config import RobotConfig, parse_robot_config, robot_config_to_dict
from topomap.store.camera_json import camera_from_dict
from topomap.store.engine import Database, now_ns
from topomap.store.labels import label_states
from topomap.store.marks import runtime_mark_states
from topomap.store.predictions import edge_prediction_rows, model_id_of
from topomap.store.records import MapInfo, NewMap
from topomap.store.schema import EdgeRow, MapRow, NodeRow, SiteRow, VisibilityRow

if TYPE_CHECKING:
    from topomap.graph import BuiltMap


logger = logging.getLogger(__name__)


class MapRepository:
    """Sites and maps; a map read back as built or with each edge's resolved state."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def get_or_create_map(
        self, site: str, name: str, origin: GeoOrigin, robot: RobotConfig
    ) -> MapInfo:
        """The map ``name`` of ``site``, created with ``origin`` and ``robot`` if absent.

        Raises:
            StoreError: the map exists in another site or for another robot.
        """
        with self._db.write() as s:
            return map_info(s, get_or_create_map_row(s, NewMap(site, name, origin, robot)))

    def get_map(self, name: str) -> MapInfo:
        """The map called ``name``.

        Raises:
            StoreError: no such map; the message lists the maps present.
        """
        with self._db.read() as s:
            row = s.scalars(select(MapRow).where(MapRow.name == name)).one_or_none()
            if row is None:
                names = sorted(s.scalars(select(MapRow.name)))
                raise StoreError(f"no map {name!r} in {self._db.target}; maps present: {names}")
            return map_info(s, row)

    def list_maps(self) -> list[MapInfo]:
        """All maps, by name."""
        with self._db.read() as s:
            return [map_info(s, r) for r in s.scalars(select(MapRow).order_by(MapRow.name))]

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
        with self._db.read() as s:
            topo = load_topo(s, map_id)
            probability = np.zeros(topo.num_edges)
            is_predicted = np.zeros(topo.num_edges, dtype=bool)
            if model is not None:
                for idx, p in edge_prediction_rows(s, map_id, model_id_of(s, model)):
                    probability[idx], is_predicted[idx] = p, True
            states = resolve_states(
                topo,
                probability,
                is_predicted,
                threshold,
                label_states(s, map_id, annotators),
                runtime_mark_states(s, map_id),
            )
        return topo.with_edge_states(states)

    def load_built(self, map_id: int) -> BuiltMap | None:
        """The map as built (edge states as built or imported) with its visibility table.

        Returns None for a map without nodes.
        """
        from topomap.graph import BuiltMap, VisibilityTable

        with self._db.read() as s:
            topo = load_topo(s, map_id)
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


def get_or_create_map_row(s: Session, new: NewMap) -> MapRow:
    """The map row of ``new``, created (with its site) if absent.

    Raises:
        StoreError: the map exists in another site or for another robot.
    """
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


def map_info(s: Session, row: MapRow) -> MapInfo:
    """The map of a row, as a topomap value."""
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


def resolve_states(
    topo: TopoMap,
    probability: npt.NDArray[np.float64],
    is_predicted: npt.NDArray[np.bool_],
    threshold: float,
    labels: Mapping[int, Traversability],
    marks: Iterable[tuple[int, Traversability]],
) -> npt.NDArray[np.int8]:
    """(E,) edge states by :meth:`MapRepository.load_map`'s rule over ``topo``'s built states.

    Strongest last: the prediction (``probability >= threshold`` where ``is_predicted``), then
    the labels, both on edges that are not driven, then the runtime marks on any edge.
    """
    states = topo.edge_states.copy()
    is_open = topo.edge_kinds != EdgeKind.DRIVEN.code
    predicted = is_predicted & is_open
    states[predicted] = np.where(
        probability[predicted] >= threshold,
        Traversability.TRAVERSABLE.code,
        Traversability.UNTRAVERSABLE.code,
    )
    for idx, state in labels.items():
        if is_open[idx]:
            states[idx] = state.code
    for idx, mark in marks:
        states[idx] = mark.code
    return states


def load_topo(s: Session, map_id: int, after: TopoMap | None = None) -> TopoMap:
    """The map's nodes and edges with each edge's state as built or imported.

    With ``after`` (the map as read before, its states as built), only the nodes and edges
    after its own are read, and appended to it: both are append-only in a map.
    """
    first_node = 0 if after is None else after.num_nodes
    first_edge = 0 if after is None else after.num_edges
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
        .where(NodeRow.map_id == map_id, NodeRow.idx >= first_node)
        .order_by(NodeRow.idx)
    ).all()
    n = len(nodes)
    if n:
        cols = list(zip(*nodes, strict=True))
        if not np.array_equal(np.asarray(cols[0]), np.arange(first_node, first_node + n)):
            raise StoreError(
                f"map id {map_id}: node indices are not {first_node}..{first_node + n - 1}"
            )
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
        .where(EdgeRow.map_id == map_id, EdgeRow.idx >= first_edge)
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
    if after is not None:
        positions = np.concatenate([after.positions, positions])
        orientations = np.concatenate([after.orientations, orientations])
        node_kinds = np.concatenate([after.node_kinds, node_kinds])
        stamps = np.concatenate([after.stamps_ns, stamps])
        edge_array = np.concatenate([after.edges, edge_array])
        edge_kinds = np.concatenate([after.edge_kinds, edge_kinds])
        edge_states = np.concatenate([after.edge_states, edge_states])
        edge_vis = np.concatenate([after.edge_visibility, edge_vis])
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
