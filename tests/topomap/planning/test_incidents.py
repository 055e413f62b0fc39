"""Edges near earlier interventions, and planning around them (and around doubt)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from topomap.config import FrontierConfig
from topomap.errors import ConfigError
from topomap.model import EdgeKind, NodeKind, TopoMap, Traversability
from topomap.planning.astar import build_adjacency, plan_path
from topomap.planning.explore import (
    ExploreConfig,
    PlanRequest,
    doubt_cost_m,
    incident_edges,
    plan_next,
    second_try,
)
from topomap.planning.incidents import edges_near, update_near

_T = Traversability.TRAVERSABLE.code
_V, _F = NodeKind.VISITED.code, NodeKind.FRONTIER.code
FRONTIERS = FrontierConfig(cell_size_m=2.0, zone_cells=10)


def _brute_force(
    positions: np.ndarray, edges: np.ndarray, points: np.ndarray, r: float
) -> np.ndarray:
    out = np.zeros(len(edges), dtype=bool)
    for e, (i, j) in enumerate(edges):
        a, b = positions[i, :2], positions[j, :2]
        for p in points:
            ab, ap = b - a, p - a
            t = 0.0 if not ab.any() else float(np.clip(ap @ ab / (ab @ ab), 0.0, 1.0))
            out[e] |= float(np.linalg.norm(ap - t * ab)) <= r
    return out


def test_edges_near_on_hand_cases() -> None:
    positions = np.array([[0.0, 0, 0], [2.0, 0, 0], [2.0, 2.0, 0], [5.0, 5.0, 0]])
    edges = np.array([[0, 1], [1, 2], [3, 3]])  # the last has length 0
    # 0.4 m beside the middle of edge 0; 0.6 m beyond the end of edge 1 (its node 2).
    points = np.array([[1.0, 0.4], [2.0, 2.6]])
    assert edges_near(positions, edges, points, 0.5).tolist() == [True, False, False]
    assert edges_near(positions, edges, points, 0.65).tolist() == [True, True, False]
    assert edges_near(positions, edges, points, 0.3).tolist() == [False, False, False]
    assert edges_near(positions, edges, np.array([[5.0, 5.2]]), 0.3).tolist() == [0, 0, 1]
    assert not edges_near(positions, edges, np.zeros((0, 2)), 1.0).any()
    assert not edges_near(positions, edges, points, 0.0).any()
    assert edges_near(positions, np.zeros((0, 2), np.int64), points, 1.0).shape == (0,)


def test_edges_near_matches_brute_force() -> None:
    rng = np.random.default_rng(3)
    positions = np.c_[rng.uniform(0, 20, (300, 2)), np.zeros(300)]
    edges = rng.integers(0, 300, (800, 2))
    edges = edges[np.hypot(*(positions[edges[:, 0], :2] - positions[edges[:, 1], :2]).T) < 3.0]
    points = rng.uniform(0, 20, (40, 2))
    for r in (0.2, 0.5, 1.5):
        got = edges_near(positions, edges, points, r)
        np.testing.assert_array_equal(got, _brute_force(positions, edges, points, r))
        assert got.any() and not got.all()


def _two_ways() -> TopoMap:
    """Start 0 and goal 1, 4 m apart: straight over node 2 (4 m) or round node 3 (4.5 m)."""
    xy = [(0.0, 0.0), (4.0, 0.0), (2.0, 0.0), (2.0, 1.03)]
    n = len(xy)
    edges = np.array([[0, 2], [1, 2], [0, 3], [1, 3]])
    return TopoMap(
        positions=np.array([(x, y, 0.0) for x, y in xy]),
        orientations=np.tile([0.0, 0, 0, 1], (n, 1)),
        node_kinds=np.array([_V, _F, _V, _V], np.int8),
        stamps_ns=np.arange(n, dtype=np.int64),
        edges=edges,
        edge_kinds=np.full(4, EdgeKind.FRONTIER.code, np.int8),
        edge_states=np.full(4, _T, np.int8),
        edge_visibility=np.zeros(4, np.int8),
    )


def test_extra_cost_picks_the_cheaper_way_and_keeps_the_length_in_metres() -> None:
    topo = _two_ways()
    plain = plan_path(build_adjacency(topo.positions, topo.edges), 0, 1)
    assert plain is not None and plain.nodes.tolist() == [0, 2, 1]
    assert plain.length_m == pytest.approx(4.0)
    extra = np.array([1.0, 0.0, 0.0, 0.0])
    costly = plan_path(build_adjacency(topo.positions, topo.edges, extra_cost_m=extra), 0, 1)
    assert costly is not None and costly.nodes.tolist() == [0, 3, 1]
    assert costly.length_m == pytest.approx(2 * np.hypot(2.0, 1.03))
    with pytest.raises(ValueError, match="extra_cost_m"):
        build_adjacency(topo.positions, topo.edges, extra_cost_m=-extra)


def _request(topo: TopoMap, config: ExploreConfig, **more: object) -> PlanRequest:
    return PlanRequest(topo, FRONTIERS, 0, np.zeros(2), 0.0, config, **more)  # type: ignore[arg-type]


def test_doubt_cost_prefers_the_edges_the_model_is_sure_of() -> None:
    topo = _two_ways()
    confidence = np.array([0.55, 0.99, 0.97, 0.97])
    config = ExploreConfig(confidence_cost_m=2.0)
    extra = doubt_cost_m(topo, confidence, 2.0)
    assert extra is not None and extra[0] == pytest.approx(-2.0 * np.log(0.55))
    assert doubt_cost_m(topo, None, 2.0) is None and doubt_cost_m(topo, confidence, 0.0) is None
    sure = plan_next(_request(topo, config, confidence=confidence), None)
    assert sure.path is not None and sure.path.nodes.tolist() == [0, 3, 1]
    assert sure.path.length_m == pytest.approx(2 * np.hypot(2.0, 1.03))
    # Off (the paper), or with the doubtful edge driven, the straight way wins.
    paper = plan_next(_request(topo, ExploreConfig(), confidence=confidence), None)
    assert paper.path is not None and paper.path.nodes.tolist() == [0, 2, 1]
    kinds = topo.edge_kinds.copy()
    kinds[0] = EdgeKind.DRIVEN.code
    driven = dataclasses.replace(topo, edge_kinds=kinds)
    again = plan_next(_request(driven, config, confidence=confidence), None)
    assert again.path is not None and again.path.nodes.tolist() == [0, 2, 1]


def _near(topo: TopoMap, points: list[tuple[float, float]], radius: float = 0.5) -> np.ndarray:
    return edges_near(topo.positions, topo.edges, np.array(points), radius)


def test_an_earlier_incident_takes_the_predicted_edges_near_it_out_of_planning() -> None:
    topo = _two_ways()
    config = ExploreConfig(incident_radius_m=0.5)
    near = _near(topo, [(2.3, -0.2)])  # beside node 2 on the straight way
    assert near.tolist() == [True, True, False, False]
    request = _request(topo, config, near_incidents=near)
    blocked = incident_edges(request)
    assert blocked is not None and blocked.tolist() == [True, True, False, False]
    around = plan_next(request, None)
    assert around.path is not None and around.path.nodes.tolist() == [0, 3, 1]
    # With no incident, the straight way.
    for off in (_request(topo, config), _request(topo, config, near_incidents=~near & False)):
        assert incident_edges(off) is None
        decision = plan_next(off, None)
        assert decision.path is not None and decision.path.nodes.tolist() == [0, 2, 1]
    # A driven edge near the spot stays usable.
    kinds = topo.edge_kinds.copy()
    kinds[[0, 1]] = EdgeKind.DRIVEN.code
    driven = _request(dataclasses.replace(topo, edge_kinds=kinds), config, near_incidents=near)
    assert incident_edges(driven) is None  # nothing left to exclude
    # Incidents on both ways leave the frontier unreachable.
    both = _request(topo, config, near_incidents=_near(topo, [(2.3, -0.2), (2.0, 1.2)]))
    assert plan_next(both, None).is_done


def test_the_incremental_answer_equals_the_whole_one_as_map_and_incidents_grow() -> None:
    rng = np.random.default_rng(5)
    positions = np.c_[rng.uniform(0, 30, (400, 2)), np.zeros(400)]
    edges = rng.integers(0, 400, (30000, 2))
    edges = edges[np.hypot(*(positions[edges[:, 0], :2] - positions[edges[:, 1], :2]).T) < 3.0]
    assert len(edges) > 500
    points = rng.uniform(0, 30, (60, 2))
    found = None
    for e, k in [(10, 0), (10, 3), (200, 3), (200, 20), (len(edges), 21), (len(edges), 60)]:
        found = update_near(found, positions, edges[:e], points[:k], 0.5)
        np.testing.assert_array_equal(found.near, edges_near(positions, edges[:e], points[:k], 0.5))
        assert found.points == k and len(found.near) == e
    assert found is not None and found.near.any()
    # Another radius, or a shorter list than before, starts afresh.
    again = update_near(found, positions, edges, points[:5], 0.8)
    np.testing.assert_array_equal(again.near, edges_near(positions, edges, points[:5], 0.8))


def test_bad_tuning_values_are_named() -> None:
    with pytest.raises(ConfigError, match="incident_radius_m"):
        ExploreConfig(incident_radius_m=-1.0)
    with pytest.raises(ConfigError, match="confidence_cost_m"):
        ExploreConfig(confidence_cost_m=float("nan"))


def test_a_second_try_forgives_incident_edges_only_when_no_other_way_is_left() -> None:
    topo = _two_ways()
    config = ExploreConfig(incident_radius_m=0.5)
    none = np.zeros(0, np.int64)
    # One way blocked: the other is open, so there is nothing to try again.
    one = _request(topo, config, near_incidents=_near(topo, [(2.3, -0.2)]))
    assert second_try(one, none, none) is None
    # Both ways blocked: the second try plans over the shorter one and forgives its edges.
    both = _request(topo, config, near_incidents=_near(topo, [(2.3, -0.2), (2.0, 1.2)]))
    chance = second_try(both, none, none)
    assert chance is not None and chance.frontier == 1
    assert chance.forgiven.tolist() == [0, 1] and chance.edges.tolist() == []
    # A mark that reopens a way beside the incidents is preferred to forgiving them.
    marked = np.array([2, 3])
    states = topo.edge_states.copy()
    states[marked] = Traversability.UNTRAVERSABLE.code
    near = _near(topo, [(2.3, -0.2)])
    either = _request(topo.with_edge_states(states), config, near_incidents=near)
    reopened = second_try(either, marked, none)
    assert reopened is not None and reopened.edges.tolist() == [2, 3]
    assert reopened.forgiven.tolist() == []
