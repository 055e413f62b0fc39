from __future__ import annotations

import itertools

import numpy as np
import pytest

from topomap.model import (
    EdgeKind,
    NodeKind,
    TopoMap,
    Traversability,
    Visibility,
    combine_image_level,
    combine_image_probabilities,
)

T, U, K = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE, Traversability.UNKNOWN


@pytest.mark.parametrize(
    ("a_images", "b_images", "expected"),
    [
        ([], [], K),  # neither end sees the other
        ([T], [], T),
        ([], [T], T),
        ([U], [], U),
        ([U, U], [U], U),
        ([U, T], [], T),  # any image of A
        ([U], [T], T),  # or any image of B
        ([U, U, U], [U, T], T),
    ],
)
def test_definition_2_truth_table(
    a_images: list[Traversability], b_images: list[Traversability], expected: Traversability
) -> None:
    assert combine_image_level(a_images + b_images) is expected


def test_definition_2_is_order_independent() -> None:
    for combo in itertools.product([T, U], repeat=3):
        expected = T if T in combo else U
        for perm in itertools.permutations(combo):
            assert combine_image_level(perm) is expected


def test_definition_2_on_probabilities_is_the_maximum_per_edge_and_agrees_with_states() -> None:
    rng = np.random.default_rng(0)
    edge_of_image = rng.integers(0, 40, 500) * 3  # gaps: not every index is an edge
    probabilities = rng.uniform(0.0, 1.0, 500)
    edges, best = combine_image_probabilities(edge_of_image, probabilities)
    assert edges.tolist() == sorted(set(edge_of_image.tolist()))
    for edge, p in zip(edges.tolist(), best.tolist(), strict=True):
        assert p == probabilities[edge_of_image == edge].max()
        # thresholded, the maximum is Definition 2 on the images' states
        states = [T if q >= 0.5 else U for q in probabilities[edge_of_image == edge]]
        assert (p >= 0.5) == (combine_image_level(states) is T)
    empty_edges, empty_best = combine_image_probabilities(np.zeros(0, np.int64), np.zeros(0))
    assert empty_edges.shape == empty_best.shape == (0,)


def test_visibility_from_flags() -> None:
    assert Visibility.from_flags(True, True) is Visibility.BIDIRECTIONAL
    assert Visibility.from_flags(True, False) is Visibility.A_TO_B
    assert Visibility.from_flags(False, True) is Visibility.B_TO_A
    assert Visibility.from_flags(False, False) is Visibility.NONE


def test_enum_codes_round_trip_and_parse_lists_choices() -> None:
    for enum in (NodeKind, EdgeKind, Traversability, Visibility):
        for member in enum:
            assert enum.from_code(member.code) is member
    assert Traversability.parse("UNTRAVERSABLE") is U
    with pytest.raises(ValueError, match="choose one of: traversable, untraversable, unknown"):
        Traversability.parse("driven")


def _tiny_map() -> TopoMap:
    return TopoMap(
        positions=np.zeros((3, 3)),
        orientations=np.tile([0, 0, 0, 1.0], (3, 1)),
        node_kinds=np.array([0, 0, 1], np.int8),
        stamps_ns=np.array([0, 1, -1]),
        edges=np.array([[0, 1], [0, 2], [1, 2]]),
        edge_kinds=np.array(
            [EdgeKind.DRIVEN.code, EdgeKind.FRONTIER.code, EdgeKind.FRONTIER.code], np.int8
        ),
        edge_states=np.array([T.code, K.code, U.code], np.int8),
        edge_visibility=np.array([0, 1, 3], np.int8),
    )


def test_map_counts_and_is_read_only() -> None:
    topo = _tiny_map()
    assert topo.count_edges() == {
        (EdgeKind.DRIVEN, T): 1,
        (EdgeKind.FRONTIER, K): 1,
        (EdgeKind.FRONTIER, U): 1,
    }
    assert topo.frontier_mask.tolist() == [False, False, True]
    assert topo.edge(2).visibility is Visibility.NONE
    with pytest.raises(ValueError, match="read-only"):
        topo.positions[0, 0] = 1.0


def test_map_rejects_bad_edges() -> None:
    topo = _tiny_map()
    with pytest.raises(ValueError, match="a < b"):
        TopoMap(
            positions=topo.positions, orientations=topo.orientations, node_kinds=topo.node_kinds,
            stamps_ns=topo.stamps_ns, edges=np.array([[1, 0]]), edge_kinds=np.zeros(1, np.int8),
            edge_states=np.zeros(1, np.int8), edge_visibility=np.zeros(1, np.int8),
        )  # fmt: skip
