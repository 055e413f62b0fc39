"""Map building: a node every d metres, k-d tree neighbours within r, visibility and frontiers.

Two paths build the same map (paper Sec. III-A, III-D):

* :func:`build_map`, the vectorised batch path over already selected node poses (one
  ``cKDTree`` and ``query_pairs``), for ingesting recordings;
* :class:`MapBuilder`, the incremental path (an :class:`~topomap.spatial.IncrementalKDTree`),
  for the on-robot explorer and for adding a recording to an existing map.

Edge rules: consecutive nodes of one recording are joined by a DRIVEN edge, which is
TRAVERSABLE; two visited nodes within r (horizontal distance <= r) by a NEIGHBOUR edge, and a
frontier node and a visited node within r by a FRONTIER edge, both UNKNOWN until labels or
predictions come from the store. Frontier nodes are never joined to each other. "A sees B" when
B's node position projects into at least one of A's cameras with A's pose as ``T_world_robot``
(:func:`topomap.geometry.camera.project`); frontier nodes have no images, so they see nothing.

Canonical order, which both paths produce: edges sorted by (b, a), i.e. in the order their
later node was added, so a builder only ever appends; visibility rows sorted by
(viewer, camera, target). The frontier nodes of :func:`build_map` follow the visited nodes, one
per frontier cell in (i, j) order, as from a :class:`MapBuilder` that adds every node and then
calls :meth:`MapBuilder.update_frontiers` once.
"""

from __future__ import annotations

from topomap.graph.batch import build_map, select_nodes
from topomap.graph.builder import MapBuilder
from topomap.graph.values import BuiltMap, FrontierUpdate, NodeUpdate, VisibilityTable
from topomap.graph.visibility import project_pairs

__all__ = [
    "BuiltMap",
    "FrontierUpdate",
    "MapBuilder",
    "NodeUpdate",
    "VisibilityTable",
    "build_map",
    "project_pairs",
    "select_nodes",
]
