"""Which edges are most useful to label next: pure scoring over map arrays, no I/O."""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping
from enum import Enum

import numpy as np
import numpy.typing as npt

from topomap.consensus import latest_labels
from topomap.model import EdgeKind, NodeKind, TopoMap, Traversability, Visibility

logger = logging.getLogger(__name__)

IndexArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

_TRAVERSABLE = 0
_UNTRAVERSABLE = 1


class QueueKind(Enum):
    """The order in which the labeling app offers edges."""

    FRONTIER = "frontier"
    """Edges to frontier nodes first (paper Sec. V-C step 2: more untraversable examples),
    then every other unlabelled labelable edge."""
    UNCERTAIN = "uncertain"
    """Unlabelled edges with a model prediction, probability nearest 0.5 first (ties in any
    fixed order)."""
    DISAGREEMENT = "disagreement"
    """Labelled edges where annotators differ, then where the human majority differs from the
    model, most confident model first (review)."""
    ALL = "all"
    """Every unlabelled labelable edge, in edge order."""
    FRONTIER_PATHS = "frontier-paths"
    """Expected effect on the explorer: unlabelled predicted edges on the planner's shortest
    paths from the robot's last node to the frontier nodes first, most paths first (ties:
    probability nearest 0.5), then the rest of the uncertain queue (see
    :func:`frontier_path_counts`)."""

    @classmethod
    def parse(cls, text: str) -> QueueKind:
        """The queue named ``text``.

        Raises:
            ValueError: no such queue; the message lists the choices.
        """
        for member in cls:
            if member.value == text.strip().lower():
                return member
        choices = ", ".join(m.value for m in cls)
        raise ValueError(f"no queue {text!r}; choose one of: {choices}")


def labelable_mask(topo: TopoMap) -> BoolArray:
    """(E,) edges a person can judge from images.

    Driven edges are traversable by construction, edges between two frontier nodes have no
    images, and an edge whose ends see each other in no image is unknown by Definition 2.
    """
    frontier = topo.node_kinds == NodeKind.FRONTIER.code
    both_frontier = frontier[topo.edges[:, 0]] & frontier[topo.edges[:, 1]]
    mask: BoolArray = (
        (topo.edge_kinds != EdgeKind.DRIVEN.code)
        & ~both_frontier
        & (topo.edge_visibility != Visibility.NONE.code)
    )
    return mask


def probability_array(probabilities: Mapping[int, float], num_edges: int) -> FloatArray:
    """(E,) probability traversable per edge index; NaN where the model has none.

    Raises:
        ValueError: an edge index is outside 0..num_edges-1.
    """
    out = np.full(num_edges, np.nan)
    if probabilities:
        idx = np.fromiter(probabilities.keys(), np.int64, len(probabilities))
        if idx.min() < 0 or idx.max() >= num_edges:
            bad = int(idx[(idx < 0) | (idx >= num_edges)][0])
            raise ValueError(f"prediction for edge {bad}; the map has edges 0..{num_edges - 1}")
        out[idx] = np.fromiter(probabilities.values(), np.float64, len(probabilities))
    return out


def vote_counts(
    labels: Iterable[tuple[int, str, Traversability]], num_edges: int
) -> npt.NDArray[np.int64]:
    """(E, 2) standing traversable / untraversable votes per edge.

    Args:
        labels: (edge index, annotator, state) in time order; the latest per annotator and
            edge counts, and UNKNOWN ("can't tell") abstains.
        num_edges: E.
    """
    votes = np.zeros((num_edges, 2), np.int64)
    for (edge, _), state in latest_labels(labels).items():
        if state is Traversability.TRAVERSABLE:
            votes[edge, _TRAVERSABLE] += 1
        elif state is Traversability.UNTRAVERSABLE:
            votes[edge, _UNTRAVERSABLE] += 1
    return votes


def rank_edges(
    topo: TopoMap,
    queue: QueueKind,
    *,
    labelled: BoolArray,
    probabilities: FloatArray | None = None,
    votes: npt.NDArray[np.int64] | None = None,
    start_node: int | None = None,
) -> IndexArray:
    """Edge indices of a queue, most useful first.

    Args:
        topo: the map.
        queue: which queue.
        labelled: (E,) edges that already have a standing label (by any human, or by the
            annotator in question, as the caller decides); left out of every queue but
            DISAGREEMENT.
        probabilities: (E,) model probability traversable, NaN where none (see
            :func:`probability_array`); needed by UNCERTAIN and FRONTIER_PATHS, used by
            DISAGREEMENT.
        votes: (E, 2) traversable / untraversable human votes (see :func:`vote_counts`);
            needed by DISAGREEMENT, used by FRONTIER_PATHS (the planner walks the edges
            people said are traversable).
        start_node: where the FRONTIER_PATHS paths start (default: the visited node with the
            latest stamp, where the robot stopped).

    Returns:
        (K,) distinct edge indices.

    Raises:
        ValueError: an array has the wrong shape.
    """
    n = topo.num_edges
    if np.shape(labelled) != (n,):
        raise ValueError(f"labelled has shape {np.shape(labelled)}, expected ({n},)")
    if probabilities is not None and np.shape(probabilities) != (n,):
        raise ValueError(f"probabilities has shape {np.shape(probabilities)}, expected ({n},)")
    if votes is not None and np.shape(votes) != (n, 2):
        raise ValueError(f"votes has shape {np.shape(votes)}, expected ({n}, 2)")
    open_mask = labelable_mask(topo) & ~labelled
    if queue is QueueKind.ALL:
        return np.flatnonzero(open_mask).astype(np.int64)
    if queue is QueueKind.FRONTIER:
        is_frontier = topo.edge_kinds == EdgeKind.FRONTIER.code
        first = np.flatnonzero(open_mask & is_frontier)
        rest = np.flatnonzero(open_mask & ~is_frontier)
        return np.concatenate([first, rest]).astype(np.int64)
    if queue is QueueKind.UNCERTAIN:
        return _uncertain(open_mask, probabilities)
    if queue is QueueKind.FRONTIER_PATHS:
        return _frontier_paths(topo, open_mask, probabilities, votes, start_node)
    return _disagreements(probabilities, votes)


def _uncertain(open_mask: BoolArray, probabilities: FloatArray | None) -> IndexArray:
    """Open edges with a prediction, probability nearest 0.5 first."""
    if probabilities is None:
        return np.zeros(0, np.int64)
    candidates = np.flatnonzero(open_mask & ~np.isnan(probabilities))
    margin = np.abs(probabilities[candidates] - 0.5)
    return candidates[np.argsort(margin)].astype(np.int64)


def _frontier_paths(
    topo: TopoMap,
    open_mask: BoolArray,
    probabilities: FloatArray | None,
    votes: npt.NDArray[np.int64] | None,
    start_node: int | None,
) -> IndexArray:
    """Open predicted edges on frontier paths (most paths first), then the uncertain queue."""
    if probabilities is None:
        return np.zeros(0, np.int64)
    if start_node is None:
        start_node = last_visited_node(topo)
    if start_node is None:
        return _uncertain(open_mask, probabilities)
    states = planning_states(topo, probabilities, votes)
    counts = frontier_path_counts(topo.with_edge_states(states), start_node)
    predicted = open_mask & ~np.isnan(probabilities)
    on_paths = np.flatnonzero(predicted & (counts > 0))
    margin = np.abs(probabilities[on_paths] - 0.5)
    first = on_paths[np.lexsort((margin, -counts[on_paths]))]
    rest = _uncertain(predicted & (counts == 0), probabilities)
    return np.concatenate([first, rest]).astype(np.int64)


def last_visited_node(topo: TopoMap) -> int | None:
    """The visited node with the latest stamp (where the robot stopped); None if none."""
    visited = np.flatnonzero(topo.visited_mask)
    if len(visited) == 0:
        return None
    return int(visited[np.argmax(topo.stamps_ns[visited])])


def planning_states(
    topo: TopoMap,
    probabilities: FloatArray,
    votes: npt.NDArray[np.int64] | None = None,
    threshold: float = 0.5,
) -> npt.NDArray[np.int8]:
    """(E,) Traversability codes as the explorer would plan on them.

    The store's resolution rule (``Store.load_map(model=...)``) on arrays, runtime marks aside:
    the human majority where people voted (a tie is untraversable), else the model's
    prediction (``probability >= threshold`` is traversable), else the state as built; driven
    edges keep their built state.

    Args:
        topo: the map as built.
        probabilities: (E,) model probability traversable, NaN where none.
        votes: (E, 2) traversable / untraversable human votes, or None for none.
        threshold: probability at and above which a prediction counts as traversable.
    """
    states = topo.edge_states.copy()
    predicted = ~np.isnan(probabilities)
    with np.errstate(invalid="ignore"):
        says_yes = probabilities >= threshold
    states[predicted] = np.where(
        says_yes[predicted], Traversability.TRAVERSABLE.code, Traversability.UNTRAVERSABLE.code
    )
    if votes is not None:
        yes, no = votes[:, _TRAVERSABLE], votes[:, _UNTRAVERSABLE]
        voted = (yes + no) > 0
        states[voted] = np.where(
            yes[voted] > no[voted],
            Traversability.TRAVERSABLE.code,
            Traversability.UNTRAVERSABLE.code,
        )
    driven = topo.edge_kinds == EdgeKind.DRIVEN.code
    states[driven] = topo.edge_states[driven]
    out: npt.NDArray[np.int8] = states.astype(np.int8)
    return out


def frontier_path_counts(topo: TopoMap, start_node: int) -> npt.NDArray[np.int64]:
    """(E,) how many of the shortest paths from ``start_node`` to the frontier nodes use each edge.

    The paths are the planner's: over :func:`topomap.planning.astar.traversable_edges` of
    ``topo`` (its edge states as given), each the shortest by length (as A* finds them; among
    paths of equal length one is taken). Unreachable frontier nodes add nothing.

    Raises:
        ValueError: ``start_node`` is not a node of the map.
    """
    # The planner (numba) loads only when this queue is asked for; topomap.queue stays light.
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    from topomap.planning.astar import traversable_edges

    n = topo.num_nodes
    if not 0 <= start_node < n:
        raise ValueError(f"start node {start_node} is not a node of the map (0..{n - 1})")
    usable = np.flatnonzero(traversable_edges(topo))
    a, b = topo.edges[usable, 0], topo.edges[usable, 1]
    # Coincident nodes: csgraph would drop a zero weight, and a shortest-path tree needs > 0.
    length = np.maximum(np.linalg.norm(topo.positions[a] - topo.positions[b], axis=1), 1e-9)
    graph = csr_matrix(
        (np.concatenate([length, length]), (np.concatenate([a, b]), np.concatenate([b, a]))),
        shape=(n, n),
    )
    distances, predecessors = dijkstra(
        graph, directed=True, indices=start_node, return_predecessors=True
    )
    # Frontier nodes at or below each node of the shortest-path tree, farthest node first, so
    # that every subtree is complete before it passes its count to its parent.
    below = topo.frontier_mask.astype(np.int64).tolist()
    parents = predecessors.tolist()
    reachable = np.flatnonzero(np.isfinite(distances))
    for v in reachable[np.argsort(-distances[reachable], kind="stable")].tolist():
        if parents[v] >= 0:
            below[parents[v]] += below[v]
    # The tree edge into each node: the usable edge between it and its predecessor.
    child = np.flatnonzero(predecessors >= 0)
    parent = predecessors[child]
    keys = a * n + b  # a < b; unique, since the map has no duplicate edges
    order = np.argsort(keys)
    wanted = np.minimum(child, parent) * n + np.maximum(child, parent)
    tree_edge = usable[order[np.searchsorted(keys, wanted, sorter=order)]]
    counts = np.zeros(topo.num_edges, np.int64)
    counts[tree_edge] = np.asarray(below, np.int64)[child]
    return counts


def _disagreements(
    probabilities: FloatArray | None, votes: npt.NDArray[np.int64] | None
) -> IndexArray:
    """Edges where annotators differ, then where the human majority differs from the model."""
    if votes is None:
        return np.zeros(0, np.int64)
    yes, no = votes[:, _TRAVERSABLE], votes[:, _UNTRAVERSABLE]
    between_humans = (yes > 0) & (no > 0)
    first = np.flatnonzero(between_humans)
    if probabilities is None:
        return first.astype(np.int64)
    voted = np.flatnonzero(((yes + no) > 0) & ~between_humans)
    p = probabilities[voted]
    predicted = ~np.isnan(p)
    differs = predicted & ((p >= 0.5) != (yes[voted] > no[voted]))
    model_only = voted[differs]
    second = model_only[np.argsort(-np.abs(p[differs] - 0.5))]
    return np.concatenate([first, second]).astype(np.int64)


__all__ = [
    "QueueKind",
    "frontier_path_counts",
    "labelable_mask",
    "last_visited_node",
    "planning_states",
    "probability_array",
    "rank_edges",
    "vote_counts",
]
