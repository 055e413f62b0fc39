"""Map statistics (``topomap stats``): counts of nodes, edges, labels and predictions."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

from sqlalchemy import func, select

from topomap.errors import StoreError
from topomap.store.engine import Database
from topomap.store.labels import latest_labels
from topomap.store.maps import MapRepository, map_info
from topomap.store.schema import (
    EdgeRow,
    LabelRow,
    MapRow,
    ModelRow,
    PredictionRow,
    RecordingRow,
)


@dataclass(frozen=True, slots=True)
class MapStats:
    """Counts that describe one map (``topomap stats``)."""

    map: str
    site: str
    recordings: int
    nodes: int
    frontier_nodes: int
    edges: dict[str, dict[str, int]]
    """Edge kind -> resolved state -> count."""
    labels: dict[str, dict[str, int]]
    """Annotator -> label state -> count (latest per annotator and edge)."""
    predictions: dict[str, int]
    """Model name -> number of edge-level predictions."""

    def to_dict(self) -> dict[str, object]:
        """A JSON-ready dictionary."""
        return {
            "map": self.map,
            "site": self.site,
            "recordings": self.recordings,
            "nodes": self.nodes,
            "frontier_nodes": self.frontier_nodes,
            "edges": self.edges,
            "labels": self.labels,
            "predictions": self.predictions,
        }


class StatsRepository:
    """Counts over one map, read from the maps, labels and predictions."""

    def __init__(self, db: Database, maps: MapRepository) -> None:
        self._db = db
        self._maps = maps

    def stats(self, map_id: int) -> MapStats:
        """Counts of nodes, edges by kind and state, labels and predictions for one map."""
        topo = self._maps.load_map(map_id)
        with self._db.read() as s:
            row = s.get(MapRow, map_id)
            if row is None:
                raise StoreError(f"no map with id {map_id}")
            info = map_info(s, row)
            n_recordings = s.scalar(select(func.count()).where(RecordingRow.map_id == map_id)) or 0
            labels: dict[str, dict[str, int]] = defaultdict(dict)
            for (_, annotator), label in sorted(
                latest_labels(
                    s, map_id, [a for a in s.scalars(select(LabelRow.annotator).distinct())]
                ).items()
            ):
                per = labels[annotator]
                per[label.state] = per.get(label.state, 0) + 1
            predictions = {
                name: int(count)
                for name, count in s.execute(
                    select(ModelRow.name, func.count(PredictionRow.id))
                    .join(PredictionRow, PredictionRow.model_id == ModelRow.id)
                    .join(EdgeRow, EdgeRow.id == PredictionRow.edge_id)
                    .where(EdgeRow.map_id == map_id)
                    .group_by(ModelRow.name)
                )
            }
        edges: dict[str, dict[str, int]] = defaultdict(dict)
        for (kind, state), count in sorted(
            topo.count_edges().items(), key=lambda kv: kv[0][0].code
        ):
            edges[kind.value][state.value] = count
        return MapStats(
            map=info.name,
            site=info.site,
            recordings=int(n_recordings),
            nodes=int(topo.visited_mask.sum()),
            frontier_nodes=int(topo.frontier_mask.sum()),
            edges=dict(edges),
            labels=dict(labels),
            predictions=predictions,
        )
