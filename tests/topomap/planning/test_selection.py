from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from topomap.config import FrontierConfig
from topomap.model import EdgeKind, NodeKind, TopoMap, Traversability
from topomap.planning.astar import build_adjacency, map_adjacency
from topomap.planning.explore import ExploreConfig, PlanRequest, plan_next, select_frontier
from topomap.planning.heuristic import Selection, bearing_errors_rad, selection_costs
from topomap.planning.selection import (
    SelectionGraph,
    frontier_clusters,
    open_tour,
    path_times_s,
)
from topomap.planning.selection_kernel import _open_tour

FRONTIERS = FrontierConfig(cell_size_m=2.0, zone_cells=40)
HERE = np.zeros(2)
EAST, NORTH = 0.0, math.pi / 2


def _layout(
    visited: list[tuple[float, float]],
    frontier: list[tuple[float, float]],
    edges: list[tuple[int, int]],
) -> TopoMap:
    """Visited nodes 0.., then frontier nodes, joined by traversable ``edges`` only."""
    xy = visited + frontier
    n = len(xy)
    kinds = [NodeKind.VISITED.code] * len(visited) + [NodeKind.FRONTIER.code] * len(frontier)
    pairs = np.sort(np.array(edges, dtype=np.int64).reshape(-1, 2), axis=1)
    edge_kinds = [
        EdgeKind.FRONTIER.code if max(a, b) >= len(visited) else EdgeKind.NEIGHBOUR.code
        for a, b in pairs.tolist()
    ]
    return TopoMap(
        positions=np.array([(x, y, 0.0) for x, y in xy]),
        orientations=np.tile([0.0, 0, 0, 1], (n, 1)),
        node_kinds=np.array(kinds, np.int8),
        stamps_ns=np.full(n, -1, np.int64),
        edges=pairs,
        edge_kinds=np.array(edge_kinds, np.int8),
        edge_states=np.full(len(pairs), Traversability.TRAVERSABLE.code, np.int8),
        edge_visibility=np.zeros(len(pairs), np.int8),
    )


def _star(frontier: list[tuple[float, float]]) -> tuple[TopoMap, SelectionGraph, np.ndarray]:
    """The robot's node 0 at the origin with a straight edge to each frontier node 1.."""
    topo = _layout([(0.0, 0.0)], frontier, [(0, k + 1) for k in range(len(frontier))])
    return topo, SelectionGraph(map_adjacency(topo), 0, FRONTIERS), np.arange(1, len(frontier) + 1)


def _choose(
    topo: TopoMap, graph: SelectionGraph, candidates: np.ndarray, yaw: float, s: Selection
) -> int | None:
    return select_frontier(topo, candidates, HERE, yaw, ExploreConfig(selection=s), graph)


def _wall() -> TopoMap:
    """Frontier A (node 4) 3 m ahead behind a wall, reached only round it (3 + 3 + 3 m), and
    frontier B (node 5) 4 m behind over an open edge pair."""
    visited = [(0.0, 0.0), (0.0, 3.0), (3.0, 3.0), (-2.0, 0.0)]
    frontier = [(3.0, 0.0), (-4.0, 0.0)]
    return _layout(visited, frontier, [(0, 1), (1, 2), (2, 4), (0, 3), (3, 5)])


def test_path_time_goes_round_the_wall_where_the_straight_line_lies() -> None:
    topo = _wall()
    graph = SelectionGraph(map_adjacency(topo), 0, FRONTIERS)
    candidates = np.array([4, 5])
    # Straight line: A 3 s ahead, B pi + 4 s behind. Graph: A pi/2 (first hop north) + 9 s.
    assert _choose(topo, graph, candidates, EAST, Selection.KINEMATIC) == 4
    assert _choose(topo, graph, candidates, EAST, Selection.EUCLIDEAN) == 4
    times = path_times_s(graph, HERE, EAST, candidates, 1.0, 1.0)
    assert times == pytest.approx([math.pi / 2 + 9.0, math.pi + 4.0])
    assert _choose(topo, graph, candidates, EAST, Selection.PATH_TIME) == 5
    assert _choose(topo, graph, candidates, EAST, Selection.TOUR) == 5


def test_plan_next_ranks_on_its_own_planning_graph_and_keeps_its_commitment() -> None:
    topo = _wall()
    frontiers = FrontierConfig(cell_size_m=2.0, zone_cells=10)
    for selection, chosen in ((Selection.KINEMATIC, 4), (Selection.PATH_TIME, 5)):
        request = PlanRequest(topo, frontiers, 0, HERE, EAST, ExploreConfig(selection=selection))
        decision = plan_next(request)
        assert sorted(decision.candidates.tolist()) == [4, 5]
        assert decision.frontier == chosen
        assert decision.path is not None and int(decision.path.nodes[-1]) == chosen
        # The frontier the robot already heads for is kept while it is reachable.
        kept = plan_next(request, current_frontier=9 - chosen)
        assert kept.frontier == 9 - chosen


def test_the_tour_cleans_the_pocket_behind_before_the_region_ahead() -> None:
    # One frontier cell 2 m behind; a front of frontier cells from 3 m to 31 m ahead.
    ahead = [(float(x), 0.0) for x in range(3, 32, 2)]
    topo, graph, candidates = _star([(-2.0, 0.0), *ahead])
    # Greedy by time: 3 s ahead beats pi + 2 s behind, and the pocket waits for the way back.
    assert _choose(topo, graph, candidates, EAST, Selection.KINEMATIC) == 2
    assert _choose(topo, graph, candidates, EAST, Selection.PATH_TIME) == 2
    assert _choose(topo, graph, candidates, EAST, Selection.TOUR) == 1


def test_the_tour_does_not_zig_zag_over_three_clusters_in_a_line() -> None:
    # Facing north, every turn is a quarter: greedy takes -2 m, then +3, then -7 (2 + 5 + 10 m);
    # the tour +3, -2, -7 (3 + 5 + 5 m).
    topo, graph, candidates = _star([(-2.0, 0.0), (3.0, 0.0), (-7.0, 0.0)])
    assert _choose(topo, graph, candidates, NORTH, Selection.KINEMATIC) == 1
    assert _choose(topo, graph, candidates, NORTH, Selection.PATH_TIME) == 1
    assert _choose(topo, graph, candidates, NORTH, Selection.TOUR) == 2


def test_in_the_first_cluster_the_tour_takes_the_candidate_of_least_path_time() -> None:
    # Two cells of one cluster 6 and 4 m ahead, a lone one far behind.
    topo, graph, candidates = _star([(6.0, 0.0), (4.0, 0.0), (-30.0, 0.0)])
    assert _choose(topo, graph, candidates, EAST, Selection.TOUR) == 2


def test_straight_line_rankings_are_unchanged_with_or_without_the_graph() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        frontier = [tuple(p) for p in rng.uniform(-20, 20, (8, 2)).tolist()]
        topo, graph, candidates = _star(frontier)
        yaw = float(rng.uniform(-math.pi, math.pi))
        for selection in (Selection.KINEMATIC, Selection.EUCLIDEAN):
            costs = selection_costs(selection, HERE, yaw, topo.positions[candidates], 1.0, 1.0)
            expected = int(candidates[int(np.argmin(costs))])
            config = ExploreConfig(selection=selection)
            assert select_frontier(topo, candidates, HERE, yaw, config) == expected
            assert select_frontier(topo, candidates, HERE, yaw, config, graph) == expected
    assert ExploreConfig().selection is Selection.KINEMATIC


def test_graph_rankings_need_the_graph() -> None:
    topo, _, candidates = _star([(1.0, 0.0)])
    for selection in (Selection.PATH_TIME, Selection.TOUR):
        assert selection.needs_graph
        with pytest.raises(ValueError, match="planning graph"):
            select_frontier(topo, candidates, HERE, 0.0, ExploreConfig(selection=selection))
        with pytest.raises(ValueError, match="planning graph"):
            selection_costs(selection, HERE, 0.0, np.ones((1, 2)), 1.0, 1.0)
    assert not Selection.KINEMATIC.needs_graph and not Selection.EUCLIDEAN.needs_graph


def test_unreachable_targets_take_forever_and_the_start_takes_no_turn() -> None:
    topo = _layout([(0.0, 0.0), (-1.0, 0.0)], [(5.0, 5.0)], [(0, 1)])
    graph = SelectionGraph(map_adjacency(topo), 0, FRONTIERS)
    times = path_times_s(graph, HERE, EAST, np.array([0, 1, 2]), 1.0, 2.0)
    assert times[0] == 0.0
    assert times[1] == pytest.approx(math.pi / 2.0 + 1.0)
    assert math.isinf(times[2])


def _reference_times(graph: SelectionGraph, yaw: float, targets: np.ndarray) -> np.ndarray:
    """scipy's Dijkstra, first hops walked up its tree in Python, numpy bearings."""
    a = graph.adjacency
    n = a.num_nodes
    matrix = csr_matrix((a.weights_m, a.indices, a.indptr), shape=(n, n))
    lengths, parents = dijkstra(matrix, indices=graph.start, return_predecessors=True)
    out = []
    for target in targets.tolist():
        if not np.isfinite(lengths[target]):
            out.append(math.inf)
            continue
        hop = target
        while hop != graph.start and parents[hop] != graph.start:
            hop = parents[hop]
        turn = (
            0.0 if hop == graph.start else abs(bearing_errors_rad(HERE, yaw, a.positions_m[hop])[0])
        )
        out.append(turn / 0.7 + lengths[target] / 1.3)
    return np.array(out)


def test_path_times_match_scipy_dijkstra_and_the_early_stop_keeps_the_least() -> None:
    rng = np.random.default_rng(11)
    for _ in range(10):
        xy = rng.uniform(-15, 15, (300, 2))
        xy[0] = 0.0
        positions = np.column_stack([xy, rng.normal(0, 0.2, len(xy))])
        pairs = cKDTree(xy).query_pairs(2.2, output_type="ndarray")
        usable = rng.uniform(size=len(pairs)) < 0.7
        graph = SelectionGraph(build_adjacency(positions, pairs, usable), 0, FRONTIERS)
        targets = np.sort(rng.choice(np.arange(1, len(xy)), 25, replace=False))
        yaw = float(rng.uniform(-math.pi, math.pi))
        full = path_times_s(graph, HERE, yaw, targets, 1.3, 0.7)
        assert full == pytest.approx(_reference_times(graph, yaw, targets))
        least = path_times_s(graph, HERE, yaw, targets, 1.3, 0.7, is_least_only=True)
        if np.isfinite(full).any():
            assert int(np.argmin(least)) == int(np.argmin(full))
            assert least.min() == full.min()
            assert np.all((least == full) | np.isinf(least))


def test_clusters_are_connected_cells_within_one_tile() -> None:
    cells = np.array([[0, 0], [1, 1], [3, 0], [4, 0], [5, 0], [0, 3], [2, 2]])
    labels = frontier_clusters(cells, tile_cells=4)
    # (0,0)-(1,1)-(2,2) touch at corners; (3,0) is two rows from (2,2); (4,0) and (5,0) touch
    # but lie in the next tile from (3,0); (0,3) is two cells from any other.
    assert labels.tolist() == [0, 0, 1, 2, 2, 3, 0]
    assert frontier_clusters(np.zeros((0, 2), np.int64)).tolist() == []
    assert frontier_clusters(np.array([[2, 2], [9, 9], [2, 2]])).tolist() == [0, 1, 0]


def test_clusters_match_the_pairwise_definition() -> None:
    rng = np.random.default_rng(5)
    for _ in range(20):
        cells = np.unique(rng.integers(-6, 14, (60, 2)), axis=0)
        rng.shuffle(cells)
        gap = np.abs(cells[:, None] - cells[None, :]).max(axis=2)
        tiles = np.floor_divide(cells, 4)
        linked = (gap <= 1) & np.all(tiles[:, None] == tiles[None, :], axis=2)
        _, expected = connected_components(csr_matrix(linked.astype(float)), directed=False)
        labels = frontier_clusters(cells, tile_cells=4)
        # The same partition: a label of one determines the label of the other, both ways.
        pairs = set(zip(labels.tolist(), expected.tolist(), strict=True))
        assert len(pairs) == len(set(labels.tolist())) == len(set(expected.tolist()))


def _tour_cost(first: np.ndarray, between: np.ndarray, order: list[int]) -> float:
    return float(first[order[0]] + sum(between[a, b] for a, b in itertools.pairwise(order)))


def test_the_tour_is_never_worse_than_greedy_and_compiled_matches_python() -> None:
    rng = np.random.default_rng(7)
    for n in (1, 2, 3, 5, 7):
        for _ in range(15):
            points = rng.uniform(0, 10, (n, 2))
            first = np.linalg.norm(points, axis=1)
            between = np.linalg.norm(points[:, None] - points[None, :], axis=2)
            order = open_tour(first, between).tolist()
            assert sorted(order) == list(range(n))
            assert order == _open_tour(first, between).tolist()
            greedy: list[int] = []
            left = set(range(n))
            while left:
                costs = {k: first[k] if not greedy else between[greedy[-1], k] for k in left}
                greedy.append(min(left, key=lambda k: (costs[k], k)))
                left.remove(greedy[-1])
            best = min(
                _tour_cost(first, between, list(p)) for p in itertools.permutations(range(n))
            )
            cost = _tour_cost(first, between, order)
            assert best - 1e-9 <= cost <= _tour_cost(first, between, greedy) + 1e-9
    assert open_tour(np.zeros(0), np.zeros((0, 0))).tolist() == []
