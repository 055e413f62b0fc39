"""The frontier-paths queue: edges on the planner's paths to the frontiers first."""

from __future__ import annotations

import numpy as np
import pytest

from topomap.model import EdgeKind, NodeKind, TopoMap, Traversability, Visibility
from topomap.queue import (
    QueueKind,
    frontier_path_counts,
    last_visited_node,
    planning_states,
    probability_array,
    rank_edges,
)

D, N, F = EdgeKind.DRIVEN, EdgeKind.NEIGHBOUR, EdgeKind.FRONTIER
T, U, X = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE, Traversability.UNKNOWN

PREDICTED = {2: 0.9, 3: 0.8, 4: 0.7, 5: 0.6, 6: 0.52, 8: 0.2, 9: 0.55}
"""Edge -> probability traversable: 8 is predicted untraversable, the rest traversable."""


def fork_map() -> TopoMap:
    """A drive 0 -> 1 -> 2 (the robot stopped at 2), visited node 3 beside it, frontiers 4-7.

    ::

        7
        |e9
        3 -e4- 5
        | \\e6  .e8 (3-4)
      e2|  \\
        2 ---- 1 ---- 0 ---- 6
        |  e1     e0     e5
       e3
        4        (e7: 4-5, two frontiers, no images)

    Positions: 0 (0, 0), 1 (1, 0), 2 (2, 0), 3 (2, 1), 4 (3, 0), 5 (3, 1), 6 (-1, 0), 7 (2, 2).
    """
    xy = [(0, 0), (1, 0), (2, 0), (2, 1), (3, 0), (3, 1), (-1, 0), (2, 2)]
    positions = np.array([[x, y, 0.0] for x, y in xy], np.float64)
    kinds = [NodeKind.VISITED] * 4 + [NodeKind.FRONTIER] * 4
    edges = np.array(
        [[0, 1], [1, 2], [2, 3], [2, 4], [3, 5], [0, 6], [1, 3], [4, 5], [3, 4], [3, 7]]
    )
    edge_kinds = [D, D, N, F, F, F, N, F, F, F]
    visibility = [Visibility.BIDIRECTIONAL] * len(edges)
    visibility[7] = Visibility.NONE
    return TopoMap(
        positions=positions,
        orientations=np.tile([0.0, 0.0, 0.0, 1.0], (len(xy), 1)),
        node_kinds=np.array([k.code for k in kinds], np.int8),
        stamps_ns=np.array([0, 10, 20, 15, -1, -1, -1, -1], np.int64),
        edges=edges,
        edge_kinds=np.array([k.code for k in edge_kinds], np.int8),
        edge_states=np.full(len(edges), X.code, np.int8),
        edge_visibility=np.array([v.code for v in visibility], np.int8),
    )


def _rank(
    topo: TopoMap,
    labelled: dict[int, Traversability] | None = None,
    start_node: int | None = None,
) -> list[int]:
    mask = np.zeros(topo.num_edges, bool)
    votes = np.zeros((topo.num_edges, 2), np.int64)
    for edge, state in (labelled or {}).items():
        mask[edge] = True
        votes[edge, 0 if state is T else 1] += 1
    ranked = rank_edges(
        topo,
        QueueKind.FRONTIER_PATHS,
        labelled=mask,
        probabilities=probability_array(PREDICTED, topo.num_edges),
        votes=votes,
        start_node=start_node,
    )
    return [int(e) for e in ranked]


def test_the_queue_is_named_frontier_paths() -> None:
    assert QueueKind.parse("frontier-paths") is QueueKind.FRONTIER_PATHS


def test_paths_start_where_the_robot_stopped() -> None:
    assert last_visited_node(fork_map()) == 2


def test_counts_how_many_frontier_paths_use_each_edge() -> None:
    topo = fork_map()
    states = planning_states(topo, probability_array(PREDICTED, topo.num_edges))
    counts = frontier_path_counts(topo.with_edge_states(states), 2)
    # 2-3 leads to frontiers 5 and 7, the drive back to frontier 6; 1-3 is a longer way to 3;
    # 3-4 is predicted untraversable and 4-5 (two frontiers) has no state: neither is walked.
    assert counts.tolist() == [1, 1, 2, 1, 1, 1, 0, 0, 0, 1]


def test_edges_on_more_frontier_paths_come_first_then_nearest_half() -> None:
    # 2-3 (two paths); then one path each by |p - 0.5|: 3-7, 0-6, 3-5, 2-4; then the
    # uncertain queue of the edges on no path: 1-3, 3-4. Driven edges are never offered.
    assert _rank(fork_map()) == [2, 9, 5, 4, 3, 6, 8]


def test_a_human_label_reroutes_the_paths() -> None:
    topo = fork_map()
    # Said traversable: 2-3 leaves the queue, the paths stay.
    assert _rank(topo, {2: T}) == [9, 5, 4, 3, 6, 8]
    # Said untraversable: the planner goes 2 -> 1 -> 3, so 1-3 carries both paths to 5 and 7.
    assert _rank(topo, {2: U}) == [6, 9, 5, 4, 3, 8]


def test_paths_from_another_start_node() -> None:
    # From 0, node 3 is nearer over 1-3 than over 1-2-3; 2-3 is on no path.
    assert _rank(fork_map(), start_node=0) == [6, 9, 5, 4, 3, 8, 2]


def test_without_a_model_the_queue_is_empty_and_a_bad_start_raises() -> None:
    topo = fork_map()
    none = np.zeros(topo.num_edges, bool)
    assert rank_edges(topo, QueueKind.FRONTIER_PATHS, labelled=none).tolist() == []
    with pytest.raises(ValueError, match=r"start node 9 is not a node of the map \(0\.\.7\)"):
        frontier_path_counts(topo, 9)


def test_counts_match_a_star_to_every_frontier_node() -> None:
    from topomap.planning.astar import map_adjacency, plan_path_reference

    rng = np.random.default_rng(3)
    n, visited = 80, 55
    positions = np.column_stack([rng.uniform(0, 20, (n, 2)), rng.uniform(0, 0.5, n)])
    pairs = np.array(
        [(i, j) for i in range(n) for j in range(i + 1, n)
         if np.linalg.norm(positions[i, :2] - positions[j, :2]) < 4.0]
    )  # fmt: skip
    kinds = np.where(np.arange(n) < visited, NodeKind.VISITED.code, NodeKind.FRONTIER.code)
    has_frontier = (pairs >= visited).any(axis=1)
    states = np.where(rng.random(len(pairs)) < 0.7, T.code, U.code)
    topo = TopoMap(
        positions=positions,
        orientations=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
        node_kinds=kinds.astype(np.int8),
        stamps_ns=np.where(np.arange(n) < visited, np.arange(n), -1).astype(np.int64),
        edges=pairs,
        edge_kinds=np.where(has_frontier, F.code, N.code).astype(np.int8),
        edge_states=states.astype(np.int8),
        edge_visibility=np.full(len(pairs), Visibility.BIDIRECTIONAL.code, np.int8),
    )
    start = last_visited_node(topo)
    assert start == visited - 1
    expected = np.zeros(topo.num_edges, np.int64)
    adjacency = map_adjacency(topo)
    reached = 0
    for goal in np.flatnonzero(topo.frontier_mask).tolist():
        path = plan_path_reference(adjacency, start, goal)
        if path is not None:
            reached += 1
            np.add.at(expected, path.edges, 1)
    assert reached > 5, "most frontier nodes are reachable"
    assert frontier_path_counts(topo, start).tolist() == expected.tolist()
