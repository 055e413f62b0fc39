"""How several annotators' labels on an edge become one state (the store's resolution rule)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping

from topomap.model import Traversability


def latest_labels(
    labels: Iterable[tuple[int, str, Traversability]],
) -> dict[tuple[int, str], Traversability]:
    """(edge index, annotator) -> that annotator's latest label on the edge.

    Args:
        labels: (edge index, annotator, state) in time order.
    """
    latest: dict[tuple[int, str], Traversability] = {}
    for edge, annotator, state in labels:
        latest[(edge, annotator)] = state
    return latest


def majority(latest: Mapping[tuple[int, str], Traversability]) -> dict[int, Traversability]:
    """Edge index -> the majority of its annotators' latest labels.

    "Can't tell" (UNKNOWN) abstains, so an edge only some annotator could judge gets their
    verdict, and one nobody could judge is left out; a tie counts as untraversable, the safe side.
    """
    votes: dict[int, Counter[Traversability]] = {}
    for (edge, _), state in latest.items():
        if state is not Traversability.UNKNOWN:
            votes.setdefault(edge, Counter())[state] += 1
    return {
        edge: Traversability.TRAVERSABLE
        if count[Traversability.TRAVERSABLE] > count[Traversability.UNTRAVERSABLE]
        else Traversability.UNTRAVERSABLE
        for edge, count in votes.items()
    }
