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
) -> IndexArray:
    """Edge indices of a queue, most useful first.

    Args:
        topo: the map.
        queue: which queue.
        labelled: (E,) edges that already have a standing label (by any human, or by the
            annotator in question, as the caller decides); left out of every queue but
            DISAGREEMENT.
        probabilities: (E,) model probability traversable, NaN where none (see
            :func:`probability_array`); needed by UNCERTAIN, used by DISAGREEMENT.
        votes: (E, 2) traversable / untraversable human votes (see :func:`vote_counts`);
            needed by DISAGREEMENT.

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
        if probabilities is None:
            return np.zeros(0, np.int64)
        candidates = np.flatnonzero(open_mask & ~np.isnan(probabilities))
        margin = np.abs(probabilities[candidates] - 0.5)
        return candidates[np.argsort(margin)].astype(np.int64)
    return _disagreements(probabilities, votes)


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
    "labelable_mask",
    "probability_array",
    "rank_edges",
    "vote_counts",
]
