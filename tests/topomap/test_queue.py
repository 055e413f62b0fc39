from __future__ import annotations

import numpy as np
import pytest

from topomap.model import EdgeKind, NodeKind, TopoMap, Traversability, Visibility
from topomap.queue import (
    QueueKind,
    labelable_mask,
    probability_array,
    rank_edges,
    vote_counts,
)

T, U, X = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE, Traversability.UNKNOWN


def small_map() -> TopoMap:
    """Nodes 0-3 visited, 4-5 frontier; edges of every kind."""
    n = 6
    kinds = [NodeKind.VISITED.code] * 4 + [NodeKind.FRONTIER.code] * 2
    edges = np.array([[0, 1], [0, 2], [1, 3], [2, 4], [3, 5], [4, 5], [1, 2]])
    edge_kinds = [EdgeKind.DRIVEN, EdgeKind.NEIGHBOUR, EdgeKind.NEIGHBOUR, EdgeKind.FRONTIER,
                  EdgeKind.FRONTIER, EdgeKind.FRONTIER, EdgeKind.NEIGHBOUR]  # fmt: skip
    vis = [Visibility.BIDIRECTIONAL, Visibility.A_TO_B, Visibility.NONE, Visibility.A_TO_B,
           Visibility.A_TO_B, Visibility.NONE, Visibility.B_TO_A]  # fmt: skip
    return TopoMap(
        positions=np.arange(n * 3, dtype=float).reshape(n, 3),
        orientations=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
        node_kinds=np.array(kinds, np.int8),
        stamps_ns=np.array([0, 1, 2, 3, -1, -1], np.int64),
        edges=edges,
        edge_kinds=np.array([k.code for k in edge_kinds], np.int8),
        edge_states=np.full(len(edges), X.code, np.int8),
        edge_visibility=np.array([v.code for v in vis], np.int8),
    )


def test_labelable_excludes_driven_frontier_pairs_and_invisible() -> None:
    assert labelable_mask(small_map()).tolist() == [False, True, False, True, True, False, True]


def test_frontier_queue_puts_frontier_edges_first_and_skips_labelled() -> None:
    topo = small_map()
    labelled = np.zeros(topo.num_edges, bool)
    assert rank_edges(topo, QueueKind.FRONTIER, labelled=labelled).tolist() == [3, 4, 1, 6]
    labelled[4] = True
    assert rank_edges(topo, QueueKind.FRONTIER, labelled=labelled).tolist() == [3, 1, 6]
    assert rank_edges(topo, QueueKind.ALL, labelled=labelled).tolist() == [1, 3, 6]


def test_uncertain_queue_orders_by_distance_from_half() -> None:
    topo = small_map()
    p = probability_array({1: 0.9, 3: 0.45, 6: 0.6, 0: 0.5}, topo.num_edges)
    ranked = rank_edges(topo, QueueKind.UNCERTAIN, labelled=np.zeros(7, bool), probabilities=p)
    assert ranked.tolist() == [3, 6, 1]  # 0 is driven; 4 has no prediction
    assert rank_edges(topo, QueueKind.UNCERTAIN, labelled=np.zeros(7, bool)).tolist() == []


def test_disagreement_queue_finds_annotator_and_model_disagreements() -> None:
    topo = small_map()
    votes = vote_counts(
        [(1, "ann", T), (1, "bob", U), (3, "ann", U), (3, "ann", T), (6, "ann", U),
         (4, "ann", X)],
        topo.num_edges,
    )  # fmt: skip
    assert votes[3].tolist() == [1, 0]  # the latest per annotator counts
    assert votes[4].tolist() == [0, 0]  # can't tell abstains
    p = probability_array({3: 0.1, 6: 0.95, 1: 0.5}, topo.num_edges)
    ranked = rank_edges(
        topo, QueueKind.DISAGREEMENT, labelled=np.ones(7, bool), probabilities=p, votes=votes
    )
    assert ranked.tolist() == [1, 6, 3]  # humans differ first, then most confident model


def test_bad_shapes_and_indices_raise_with_the_value() -> None:
    topo = small_map()
    with pytest.raises(ValueError, match=r"labelled has shape \(3,\), expected \(7,\)"):
        rank_edges(topo, QueueKind.ALL, labelled=np.zeros(3, bool))
    with pytest.raises(ValueError, match="prediction for edge 9"):
        probability_array({9: 0.5}, 7)
    with pytest.raises(ValueError, match="choose one of: frontier, uncertain"):
        QueueKind.parse("random")
