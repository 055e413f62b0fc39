from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from topomap.spatial import IncrementalKDTree, nearest_of

coordinate = st.floats(min_value=-50.0, max_value=50.0, allow_nan=False, allow_infinity=False)
point = st.tuples(coordinate, coordinate)


def _brute_radius(points: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    delta = points - centre
    return np.flatnonzero(np.hypot(delta[:, 0], delta[:, 1]) <= radius)


def _near_boundary(points: np.ndarray, centre: np.ndarray, radius: float) -> bool:
    delta = points - centre
    return bool(np.any(np.abs(np.hypot(delta[:, 0], delta[:, 1]) - radius) < 1e-9))


@settings(max_examples=60, deadline=None)
@given(
    points=st.lists(point, min_size=0, max_size=400),
    queries=st.lists(point, min_size=1, max_size=5),
    radius=st.floats(min_value=0.0, max_value=30.0),
    buffer_size=st.integers(min_value=1, max_value=40),
    batch=st.integers(min_value=1, max_value=50),
)
def test_radius_query_matches_brute_force_after_every_batch(
    points: list[tuple[float, float]],
    queries: list[tuple[float, float]],
    radius: float,
    buffer_size: int,
    batch: int,
) -> None:
    tree = IncrementalKDTree(buffer_size=buffer_size)
    all_points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    for start in range(0, len(all_points), batch):
        indices = tree.insert_many(all_points[start : start + batch])
        np.testing.assert_array_equal(indices, np.arange(start, min(start + batch, len(points))))
        inserted = all_points[: start + batch]
        for query in queries:
            centre = np.asarray(query)
            if _near_boundary(inserted, centre, radius):
                continue
            found = tree.query_radius(centre, radius)
            np.testing.assert_array_equal(found, _brute_radius(inserted, centre, radius))
    assert len(tree) == len(points)


@settings(max_examples=60, deadline=None)
@given(
    points=st.lists(point, min_size=1, max_size=300),
    query=point,
    k=st.integers(min_value=1, max_value=10),
    buffer_size=st.integers(min_value=1, max_value=40),
)
def test_nearest_matches_brute_force(
    points: list[tuple[float, float]], query: tuple[float, float], k: int, buffer_size: int
) -> None:
    tree = IncrementalKDTree(buffer_size=buffer_size)
    for p in points:
        tree.insert(np.asarray(p))
    all_points = np.asarray(points, dtype=np.float64)
    centre = np.asarray(query)
    indices, distances = tree.query_nearest(centre, k)
    expected_distances = np.sort(np.hypot(*(all_points - centre).T))[: min(k, len(points))]
    np.testing.assert_allclose(distances, expected_distances, rtol=0, atol=1e-9)
    brute_indices, _ = nearest_of(all_points, np.arange(len(points)), centre, k)
    np.testing.assert_array_equal(indices, brute_indices)


def test_nearest_breaks_ties_by_lower_index() -> None:
    tree = IncrementalKDTree(buffer_size=2)
    # Four points at distance 1 from the origin, inserted so that they land in different trees.
    for p in [(0.0, 1.0), (1.0, 0.0), (0.0, -1.0), (-1.0, 0.0), (5.0, 5.0)]:
        tree.insert(np.asarray(p))
    indices, distances = tree.query_nearest(np.zeros(2), 2)
    np.testing.assert_array_equal(indices, [0, 1])
    np.testing.assert_allclose(distances, [1.0, 1.0])


def test_tree_count_stays_logarithmic() -> None:
    tree = IncrementalKDTree(buffer_size=8)
    rng = np.random.default_rng(3)
    for p in rng.uniform(-10, 10, size=(8 * 1024 + 5, 2)):
        tree.insert(p)
    # 8 * 1024 points with a buffer of 8 form 1024 = 2**10 buffer loads: the binary counter then
    # holds a single tree (the 5 newest points are still in the buffer).
    assert tree.num_trees == 1
    assert len(tree) == 8 * 1024 + 5
    tree.insert_many(rng.uniform(-10, 10, size=(3, 2)))
    assert tree.num_trees == 2


def test_empty_tree_answers_nothing() -> None:
    tree = IncrementalKDTree()
    assert tree.query_radius(np.zeros(2), 5.0).size == 0
    indices, distances = tree.query_nearest(np.zeros(2), 3)
    assert indices.size == 0 and distances.size == 0


def test_points_are_read_only_and_in_order() -> None:
    tree = IncrementalKDTree(buffer_size=2)
    tree.insert_many(np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]))
    np.testing.assert_array_equal(tree.points, [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    with pytest.raises(ValueError, match="read-only"):
        tree.points[0, 0] = 9.0


def test_non_finite_point_is_refused() -> None:
    tree = IncrementalKDTree()
    with pytest.raises(ValueError, match="finite"):
        tree.insert(np.array([np.nan, 0.0]))
