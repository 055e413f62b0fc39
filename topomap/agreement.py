"""Whether people and a model agree on each edge: the classes of the labeling app's agreement view.

The human side is the majority of the people's latest labels (:func:`topomap.consensus.majority`,
"can't tell" abstains), the model side its edge probability at a threshold; each edge falls in
exactly one :class:`EdgeAgreement` class.
"""

from __future__ import annotations

from collections.abc import Mapping
from enum import Enum

import numpy as np
import numpy.typing as npt

from topomap.model import Traversability

FloatArray = npt.NDArray[np.float64]
CodeArray = npt.NDArray[np.int8]


class EdgeAgreement(Enum):
    """How the human majority and a model's prediction relate on one edge."""

    AGREE = "agree"
    """People and the model give the same state (traversable or untraversable)."""
    DISAGREE = "disagree"
    """People and the model give opposite states."""
    ONLY_MODEL = "only model"
    """The model predicted the edge; no person judged it."""
    ONLY_HUMAN = "only human"
    """People judged the edge; the model has no prediction for it."""
    NEITHER = "neither"
    """Nobody judged the edge."""

    @property
    def code(self) -> int:
        """Index of the member in declaration order (the codes :func:`classify_agreement` gives)."""
        return _ORDER.index(self)


_ORDER = tuple(EdgeAgreement)


def classify_agreement(
    human_states: Mapping[int, Traversability],
    probabilities: FloatArray | None,
    num_edges: int,
    threshold: float = 0.5,
) -> CodeArray:
    """(E,) :attr:`EdgeAgreement.code` per edge.

    Args:
        human_states: Edge index -> the people's majority state; UNKNOWN counts as not judged.
        probabilities: (E,) the model's probability traversable, NaN where it has none; None
            without a model.
        num_edges: E.
        threshold: Probability at or above which the model says traversable.

    Raises:
        ValueError: ``probabilities`` is not (E,), or an edge index is outside 0..E-1.
    """
    if probabilities is not None and np.shape(probabilities) != (num_edges,):
        raise ValueError(
            f"probabilities has shape {np.shape(probabilities)}, expected ({num_edges},)"
        )
    human = np.full(num_edges, -1, np.int8)  # -1 none, 1 traversable, 0 untraversable
    for edge, state in human_states.items():
        if not 0 <= edge < num_edges:
            raise ValueError(f"label on edge {edge}; the map has edges 0..{num_edges - 1}")
        if state is not Traversability.UNKNOWN:
            human[edge] = 1 if state is Traversability.TRAVERSABLE else 0
    has_human = human >= 0
    if probabilities is None:
        has_model = np.zeros(num_edges, bool)
        model = np.zeros(num_edges, np.int8)
    else:
        has_model = ~np.isnan(probabilities)
        model = (np.nan_to_num(probabilities, nan=0.0) >= threshold).astype(np.int8)
    codes = np.full(num_edges, EdgeAgreement.NEITHER.code, np.int8)
    both = has_human & has_model
    codes[both & (human == model)] = EdgeAgreement.AGREE.code
    codes[both & (human != model)] = EdgeAgreement.DISAGREE.code
    codes[has_model & ~has_human] = EdgeAgreement.ONLY_MODEL.code
    codes[has_human & ~has_model] = EdgeAgreement.ONLY_HUMAN.code
    return codes


def count_agreement(codes: CodeArray) -> dict[EdgeAgreement, int]:
    """Edges per class (every class present, zero counts included), from (E,) codes."""
    counts = np.bincount(codes.astype(np.int64), minlength=len(_ORDER))
    return {member: int(counts[member.code]) for member in _ORDER}


__all__ = ["EdgeAgreement", "classify_agreement", "count_agreement"]
