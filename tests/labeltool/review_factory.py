"""A hand-made review in a real store: a model's edge and image predictions and people's labels.

Map ``forest-a`` of site ``site-a`` (the lawnmower site of :mod:`site_factory`), seven judgeable
edges ``e[0..6]``, model ``trav-test``:

| edge | labels (oldest first)               | model | people's majority | agreement  |
| ---- | ----------------------------------- | ----- | ----------------- | ---------- |
| e0   | alice T, bob U, oracle U            | 0.83  | U (a tie)         | disagree   |
| e1   | alice U, bob U                      | 0.95  | U                 | disagree   |
| e2   | alice U                             | 0.60  | U                 | disagree   |
| e3   | alice T                             | 0.90  | T                 | agree      |
| e4   | oracle U                            | 0.90  | none (oracle)     | only model |
| e5   | alice T, then alice U               | 0.20  | U                 | agree      |
| e6   | bob T                               | none  | T                 | only human |

Image-level predictions exist for e0 only: node A's left 0.83 and front 0.41 toward B, node
B's right 0.12 toward A.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from site_factory import write_site

from topomap.model import NodeKind, TopoMap, Traversability
from topomap.queue import labelable_mask
from topomap.store.records import LabelRecord
from topomap.store.store import ORACLE_ANNOTATOR, Store

MODEL = "trav-test"
T, U = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE
PROBABILITIES = (0.83, 0.95, 0.60, 0.90, 0.90, 0.20)
"""The model on e0..e5 (e6 has no prediction)."""


@dataclass(frozen=True)
class ReviewedSite:
    db: Path
    map_id: int
    edges: list[int]
    """e0..e6 of the table above."""
    ends: tuple[int, int]
    """Nodes A and B of e0."""


def judgeable_edges(topo: TopoMap, count: int) -> list[int]:
    """The first ``count`` labelable edges between two visited nodes."""
    visited = topo.node_kinds == NodeKind.VISITED.code
    both = visited[topo.edges[:, 0]] & visited[topo.edges[:, 1]]
    found = np.flatnonzero(labelable_mask(topo) & both)[:count]
    assert len(found) == count
    return [int(e) for e in found]


def write_reviewed_site(db: Path) -> ReviewedSite:
    map_id = write_site(db)
    with Store.open(db) as store:
        topo = store.load_map(map_id)
        e = judgeable_edges(topo, 7)
        a, b = (int(x) for x in topo.edges[e[0]])
        store.register_model(MODEL, "trav", "/models/trav-test", {})
        store.add_predictions(
            map_id,
            MODEL,
            dict(zip(e[:6], PROBABILITIES, strict=True)),
            [(a, "left", b, 0.83), (a, "front", b, 0.41), (b, "right", a, 0.12)],
        )
        store.add_labels(
            map_id,
            [
                LabelRecord(e[0], T, "alice"),
                LabelRecord(e[0], U, "bob"),
                LabelRecord(e[0], U, ORACLE_ANNOTATOR),
                LabelRecord(e[1], U, "alice"),
                LabelRecord(e[1], U, "bob"),
                LabelRecord(e[2], U, "alice"),
                LabelRecord(e[3], T, "alice"),
                LabelRecord(e[4], U, ORACLE_ANNOTATOR),
                LabelRecord(e[5], T, "alice"),
                LabelRecord(e[5], U, "alice"),
                LabelRecord(e[6], T, "bob"),
            ],
        )
    return ReviewedSite(db, map_id, e, (a, b))
