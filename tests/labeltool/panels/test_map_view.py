"""labeltool.panels.map_view: picking on the map and the edge colours."""

from __future__ import annotations

import numpy as np
from site_factory import lawnmower_map, sim_robot

from labeltool.panels.map_view import edge_sources, pick
from topomap.model import Traversability


def test_click_ray_picks_node_then_edge() -> None:
    topo = lawnmower_map(sim_robot()).topo
    above_node = topo.positions[5] + np.array([0.0, 0.0, 10.0])
    hit = pick(topo, above_node, np.array([0.0, 0.0, -1.0]))
    assert (hit.node, hit.edge) == (5, None)
    a, b = topo.edges[0]
    middle = (topo.positions[a] + topo.positions[b]) / 2
    hit = pick(topo, middle + np.array([0.0, 0.0, 10.0]), np.array([0.0, 0.0, -1.0]), 0.1)
    assert hit.node is None and hit.edge is not None
    ea, eb = topo.positions[topo.edges[hit.edge]]
    t = np.clip(np.dot(middle - ea, eb - ea) / np.dot(eb - ea, eb - ea), 0.0, 1.0)
    assert np.linalg.norm(ea + t * (eb - ea) - middle) < 0.1  # the picked edge passes there
    miss = pick(topo, np.array([100.0, 100.0, 10.0]), np.array([0.0, 0.0, -1.0]))
    assert (miss.node, miss.edge) == (None, None)


def test_edge_colours_prefer_human_over_model() -> None:
    topo = lawnmower_map(sim_robot()).topo
    p = np.full(topo.num_edges, np.nan)
    neighbour = [e for e in range(topo.num_edges) if topo.edge(e).kind.value != "driven"][:2]
    p[neighbour] = [0.9, 0.2]
    sources = edge_sources(topo, {neighbour[0]: Traversability.UNTRAVERSABLE}, p)
    assert sources[neighbour[0]] == "human untraversable"
    assert sources[neighbour[1]] == "model untraversable"
    assert sources[0] == "driven"
