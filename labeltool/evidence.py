"""What the model and the annotators said about one edge, as the edge panel shows it."""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

from labeltool.session import MapContext
from topomap.model import NodeKind, Traversability
from topomap.store.records import StoredLabel
from topomap.store.store import ORACLE_ANNOTATOR, Store

logger = logging.getLogger(__name__)

DEFAULT_THRESHOLD = 0.5
"""Probability at or above which the model says traversable (as the queues and review read it)."""
NO_MODEL_HINT = (
    "**Model**: none chosen. Start with `--model NAME` or type a model's name in the Model box "
    "to see its edge and image probabilities."
)
"""What the panel says when no model is chosen, so a new user knows where the numbers come from."""


class ImageVerdict(NamedTuple):
    """The model's probability on one camera image of a viewer node toward the other node."""

    camera: str
    probability: float | None
    """Probability traversable; None where the model has none (the other node is not in view)."""


def _state_of(probability: float, threshold: float) -> Traversability:
    return Traversability.TRAVERSABLE if probability >= threshold else Traversability.UNTRAVERSABLE


@dataclass(frozen=True, slots=True)
class EdgeEvidence:
    """The model's and the annotators' verdicts on one edge."""

    edge: int
    a: int
    """The edge's first node (blue)."""
    b: int
    """The edge's second node (yellow)."""
    model: str | None
    """The chosen model; None when none is."""
    edge_probability: float | None
    """The model's probability that the edge is traversable; None without one."""
    images_a: tuple[ImageVerdict, ...]
    """Per camera of A (camera order), the model on that image toward B."""
    images_b: tuple[ImageVerdict, ...]
    """Per camera of B, the model on that image toward A."""
    labels: tuple[tuple[str, Traversability], ...]
    """(annotator, latest standing label) of the people, by name; the oracle last if shown."""
    is_review: bool = False
    """Whether the edge came from the disagreement queue (the panel then says why)."""
    threshold: float = DEFAULT_THRESHOLD

    def model_markdown(self) -> str:
        """The model's edge-level verdict, e.g. ``**Model trav-v1**: edge 0.83, traversable``."""
        if self.model is None:
            return NO_MODEL_HINT
        if self.edge_probability is None:
            return f"**Model {self.model}**: no prediction for edge {self.edge}."
        state = _state_of(self.edge_probability, self.threshold)
        return (
            f"**Model {self.model}**: edge {self.edge_probability:.2f}, {state.value} "
            f"(threshold {self.threshold:.2f}; the edge takes its best image)"
        )

    def images_markdown(self, end: str) -> str:
        """The model on each image of node ``end`` (``"A"`` or ``"B"``) toward the other node.

        Raises:
            ValueError: ``end`` is neither ``"A"`` nor ``"B"``.
        """
        if end not in ("A", "B"):
            raise ValueError(f"end {end!r}: choose 'A' or 'B'")
        if self.model is None:
            return ""
        viewer, target = (self.a, self.b) if end == "A" else (self.b, self.a)
        verdicts = self.images_a if end == "A" else self.images_b
        other = "B" if end == "A" else "A"
        if not verdicts:
            return f"Model on node {end} ({viewer}): no images (a frontier node, or none stored)."
        parts = [
            f"{v.camera} {v.probability:.2f}" if v.probability is not None else f"{v.camera} –"
            for v in verdicts
        ]
        return f"Model on node {end} ({viewer}) toward node {other} ({target}): " + " · ".join(
            parts
        )

    def labels_markdown(self) -> str:
        """Each annotator's standing label, and in review why the edge is in the queue."""
        if not self.labels:
            text = "**Labels**: none yet."
        else:
            text = "**Labels**: " + " · ".join(
                f"{_annotator_name(name)}: {state.value}" for name, state in self.labels
            )
        if self.is_review:
            people = {name: state for name, state in self.labels if name != ORACLE_ANNOTATOR}
            why = disagreement_reason(people, self.edge_probability, self.model, self.threshold)
            text += f"  \n**Why in review**: {why}"
        return text


def _annotator_name(name: str) -> str:
    return f"{name} (simulator ground truth)" if name == ORACLE_ANNOTATOR else name


def _say(people: Mapping[str, Traversability], state: Traversability) -> str:
    """``'alice says'`` or ``'alice, bob say'`` for those who gave ``state``; "" if nobody."""
    names = sorted(n for n, s in people.items() if s is state)
    if not names:
        return ""
    return f"{', '.join(names)} {'says' if len(names) == 1 else 'say'}"


def disagreement_reason(
    people: Mapping[str, Traversability],
    probability: float | None,
    model: str | None,
    threshold: float = DEFAULT_THRESHOLD,
) -> str:
    """Who disagrees with whom on an edge, by the disagreement queue's rule.

    Annotators who differ come first; otherwise the people's majority against the model.
    "Can't tell" abstains, as in the store's resolution.

    Args:
        people: Annotator -> their latest standing label (people only, no oracle).
        probability: The model's probability traversable on the edge; None without one.
        model: The model's name; None without one.
        threshold: Probability at or above which the model says traversable.
    """
    yes = _say(people, Traversability.TRAVERSABLE)
    no = _say(people, Traversability.UNTRAVERSABLE)
    if yes and no:
        return f"annotators disagree: {yes} traversable, {no} untraversable."
    if not yes and not no:
        return "no person has judged this edge (opened from the map)."
    majority = Traversability.TRAVERSABLE if yes else Traversability.UNTRAVERSABLE
    who = yes or no
    if model is None or probability is None:
        return f"{who} {majority.value}; no model prediction to compare with."
    said = _state_of(probability, threshold)
    if said is majority:
        return f"{who} {majority.value}, and model {model} agrees ({probability:.2f})."
    return (
        f"people and model disagree: {who} {majority.value}, "
        f"model {model} says {said.value} ({probability:.2f})."
    )


def edge_labels(
    labels: Sequence[StoredLabel], edge: int, *, show_oracle: bool
) -> tuple[tuple[str, Traversability], ...]:
    """(annotator, latest standing label) on ``edge``: people by name, then the oracle if shown.

    Args:
        labels: The map's standing labels, oldest first.
        edge: The edge index.
        show_oracle: Include the simulator's ground truth (review); a person labelling an
            edge should not see it.
    """
    latest: dict[str, Traversability] = {}
    for label in labels:
        if label.edge_index == edge:
            latest[label.annotator] = label.state
    people = sorted((n, s) for n, s in latest.items() if n != ORACLE_ANNOTATOR)
    if show_oracle and ORACLE_ANNOTATOR in latest:
        people.append((ORACLE_ANNOTATOR, latest[ORACLE_ANNOTATOR]))
    return tuple(people)


def image_verdicts(
    rows: Sequence[tuple[int, str, int, float]], cameras: Sequence[str], viewer: int, target: int
) -> tuple[ImageVerdict, ...]:
    """Per camera (in ``cameras`` order), the model's probability on viewer's image of target.

    Args:
        rows: (viewer node, camera, target node, probability), as the store gives them.
        cameras: The map's camera names, in order.
        viewer: The node whose images are meant.
        target: The node they look toward.
    """
    found = {cam: p for v, cam, t, p in rows if v == viewer and t == target}
    return tuple(ImageVerdict(cam, found.get(cam)) for cam in cameras)


def read_evidence(
    store: Store,
    context: MapContext,
    edge: int,
    model: str | None,
    *,
    is_review: bool = False,
    threshold: float = DEFAULT_THRESHOLD,
) -> EdgeEvidence:
    """What ``model`` and the annotators said about one edge of the map.

    Args:
        store: The store.
        context: The map.
        edge: The edge index.
        model: The chosen model's name, or None.
        is_review: The edge came from the disagreement queue: show the oracle's label too and
            say why the edge is there.
        threshold: Probability at or above which the model says traversable.

    Raises:
        StoreError: ``model`` is not in the store; the message lists the models present.
    """
    map_id = context.info.id
    a, b = (int(x) for x in context.topo.edges[edge])
    labels = edge_labels(store.labels(map_id), edge, show_oracle=is_review)
    probability = None
    images_a: tuple[ImageVerdict, ...] = ()
    images_b: tuple[ImageVerdict, ...] = ()
    if model is not None:
        probability = store.edge_predictions(map_id, model).get(edge)
        rows = store.image_predictions(map_id, model, viewers=(a, b))
        cameras = [c.name for c in context.info.cameras]
        kinds = context.topo.node_kinds
        if kinds[a] == NodeKind.VISITED.code:
            images_a = image_verdicts(rows, cameras, a, b)
        if kinds[b] == NodeKind.VISITED.code:
            images_b = image_verdicts(rows, cameras, b, a)
    return EdgeEvidence(
        edge, a, b, model, probability, images_a, images_b, labels, is_review, threshold
    )


__all__ = [
    "DEFAULT_THRESHOLD",
    "NO_MODEL_HINT",
    "EdgeEvidence",
    "ImageVerdict",
    "disagreement_reason",
    "edge_labels",
    "image_verdicts",
    "read_evidence",
]
