from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from topomap.model import EdgeKind, NodeKind, TopoMap, Traversability, Visibility
from topomap.planning.astar import (
    Path,
    build_adjacency,
    choose_landmarks,
    map_adjacency,
    plan_path,
    plan_path_reference,
    traversable_edges,
)
from topomap.planning.astar_kernel import node_of_entry


def _random_graph(seed: int, n: int, p: float) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    positions = rng.uniform(0, 10, (n, 3))
    pairs = np.array([(a, b) for a in range(n) for b in range(a + 1, n)], dtype=np.int64)
    keep = rng.uniform(size=len(pairs)) < p if len(pairs) else np.zeros(0, bool)
    return positions, pairs[keep].reshape(-1, 2)


def _dijkstra_lengths(positions: np.ndarray, edges: np.ndarray, start: int) -> np.ndarray:
    n = len(positions)
    w = np.linalg.norm(positions[edges[:, 0]] - positions[edges[:, 1]], axis=1)
    graph = csr_matrix((w, (edges[:, 0], edges[:, 1])), shape=(n, n))
    return np.asarray(dijkstra(graph, directed=False, indices=start))


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    n=st.integers(2, 30),
    p=st.floats(0.05, 0.6),
    data=st.data(),
)
def test_astar_length_equals_dijkstra_on_random_graphs(
    seed: int, n: int, p: float, data: st.DataObject
) -> None:
    positions, edges = _random_graph(seed, n, p)
    start = data.draw(st.integers(0, n - 1))
    goal = data.draw(st.integers(0, n - 1))
    adjacency = build_adjacency(positions, edges)
    landmarks = choose_landmarks(adjacency, count=3, seed_node=start)
    expected = _dijkstra_lengths(positions, edges, start)[goal]
    # The compiled search and the pure-Python reference, each without and with ALT landmarks.
    for plan in (plan_path, plan_path_reference):
        for marks in (None, landmarks):
            path = plan(adjacency, start, goal, marks)
            if not np.isfinite(expected):
                assert path is None
                continue
            assert path is not None
            _check_path(positions, edges, path, start, goal, expected)


def _check_path(
    positions: np.ndarray, edges: np.ndarray, path: Path, start: int, goal: int, expected: float
) -> None:
    assert path.length_m == pytest.approx(expected, rel=1e-9, abs=1e-9)
    assert path.nodes[0] == start and path.nodes[-1] == goal
    # The path walks real edges and its length is the sum of theirs.
    walked = edges[path.edges]
    for (u, v), (a, b) in zip(
        zip(path.nodes[:-1], path.nodes[1:], strict=True), walked, strict=True
    ):
        assert {int(u), int(v)} == {int(a), int(b)}
    lengths = np.linalg.norm(positions[walked[:, 0]] - positions[walked[:, 1]], axis=1)
    assert lengths.sum() == pytest.approx(path.length_m)


def test_compiled_search_matches_reference_on_a_geometric_graph() -> None:
    rng = np.random.default_rng(7)
    xy = rng.uniform(0, 40, (1500, 2))
    positions = np.column_stack([xy, rng.normal(0, 0.1, len(xy))])
    edges = np.sort(cKDTree(xy).query_pairs(1.6, output_type="ndarray"), axis=1).astype(np.int64)
    adjacency = build_adjacency(positions, edges)
    landmarks = choose_landmarks(adjacency, count=4)
    for start, goal in rng.integers(0, len(xy), (25, 2)).tolist():
        expected = _dijkstra_lengths(positions, edges, start)[goal]
        reference = plan_path_reference(adjacency, start, goal)
        for marks in (None, landmarks):
            fast = plan_path(adjacency, start, goal, marks)
            if not np.isfinite(expected):
                assert fast is None and reference is None
                continue
            assert fast is not None and reference is not None
            assert fast.length_m == pytest.approx(reference.length_m, rel=1e-12)
            _check_path(positions, edges, fast, start, goal, expected)


def test_node_of_entry_finds_the_row_of_every_csr_entry() -> None:
    positions, edges = _random_graph(3, 12, 0.4)
    adjacency = build_adjacency(positions, edges)
    rows = np.repeat(np.arange(adjacency.num_nodes), np.diff(adjacency.indptr))
    found = [node_of_entry(adjacency.indptr, k) for k in range(len(adjacency.indices))]
    assert found == rows.tolist()


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(1, 40), p=st.floats(0.0, 0.6))
def test_adjacency_rows_are_a_stable_sort_of_both_directions(seed: int, n: int, p: float) -> None:
    positions, edges = _random_graph(seed, n, p)
    rng = np.random.default_rng(seed)
    edges = edges[rng.permutation(len(edges))]  # any order, not only the canonical one
    usable = rng.uniform(size=len(edges)) < 0.8
    adjacency = build_adjacency(positions, edges, usable)
    ids = np.flatnonzero(usable)
    a, b = edges[ids, 0], edges[ids, 1]
    length = np.linalg.norm(positions[a] - positions[b], axis=1)
    order = np.argsort(np.concatenate([a, b]), kind="stable")
    assert np.array_equal(adjacency.indices, np.concatenate([b, a])[order])
    assert np.array_equal(adjacency.weights_m, np.concatenate([length, length])[order])
    assert np.array_equal(adjacency.edge_ids, np.concatenate([ids, ids])[order])
    counts = np.bincount(np.concatenate([a, b]), minlength=n)
    assert np.array_equal(adjacency.indptr, np.concatenate([[0], np.cumsum(counts)]))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(1, 40), p=st.floats(0.0, 0.2))
def test_reached_from_is_the_connected_component_of_the_start(seed: int, n: int, p: float) -> None:
    positions, edges = _random_graph(seed, n, p)
    adjacency = build_adjacency(positions, edges)
    labels = adjacency.components()
    for start in range(n):
        assert np.array_equal(adjacency.reached_from(start), labels == labels[start])


def _line_map(states: list[Traversability], kinds: list[EdgeKind]) -> TopoMap:
    n = len(states) + 1
    positions = np.stack([np.arange(n, dtype=float), np.zeros(n), np.zeros(n)], axis=1)
    return TopoMap(
        positions=positions,
        orientations=np.tile([0.0, 0, 0, 1], (n, 1)),
        node_kinds=np.full(n, NodeKind.VISITED.code, np.int8),
        stamps_ns=np.arange(n, dtype=np.int64),
        edges=np.stack([np.arange(n - 1), np.arange(1, n)], axis=1),
        edge_kinds=np.array([k.code for k in kinds], np.int8),
        edge_states=np.array([s.code for s in states], np.int8),
        edge_visibility=np.full(n - 1, Visibility.NONE.code, np.int8),
    )


def test_unknown_edges_are_never_walked() -> None:
    topo = _line_map(
        [Traversability.TRAVERSABLE, Traversability.UNKNOWN],
        [EdgeKind.NEIGHBOUR, EdgeKind.NEIGHBOUR],
    )
    assert traversable_edges(topo).tolist() == [True, False]
    adjacency = map_adjacency(topo)
    assert plan_path(adjacency, 0, 1) is not None
    assert plan_path(adjacency, 0, 2) is None


def test_driven_edges_count_unless_marked_untraversable() -> None:
    topo = _line_map(
        [Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE, Traversability.UNKNOWN],
        [EdgeKind.DRIVEN, EdgeKind.DRIVEN, EdgeKind.DRIVEN],
    )
    assert traversable_edges(topo).tolist() == [True, False, True]


def test_path_avoids_nodes_outside_allowed_set() -> None:
    # Square 0-1-2 with a shortcut 0-3-2 through a node that is not allowed.
    positions = np.array([[0, 0, 0], [0, 2, 0], [2, 2, 0], [1, 1, 0]], dtype=float)
    edges = np.array([[0, 1], [1, 2], [0, 3], [2, 3]])
    allowed = np.array([True, True, True, False])
    free = plan_path(build_adjacency(positions, edges), 0, 2)
    fenced = plan_path(build_adjacency(positions, edges, allowed_nodes=allowed), 0, 2)
    assert free is not None and free.nodes.tolist() == [0, 3, 2]
    assert fenced is not None and fenced.nodes.tolist() == [0, 1, 2]


def test_start_equal_goal_is_an_empty_path() -> None:
    adjacency = build_adjacency(np.zeros((1, 3)), np.zeros((0, 2), np.int64))
    path = plan_path(adjacency, 0, 0)
    assert path is not None and path.nodes.tolist() == [0] and path.length_m == 0.0


def test_bad_node_index_names_the_range() -> None:
    adjacency = build_adjacency(np.zeros((2, 3)), np.array([[0, 1]]))
    with pytest.raises(ValueError, match=r"nodes 0\.\.1"):
        plan_path(adjacency, 0, 5)
