"""Review of a map's labels: confusion matrix model vs human (paper Fig. 5), Cohen's kappa."""

from __future__ import annotations

import itertools
import json
import logging
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from topomap.consensus import latest_labels, majority
from topomap.model import Traversability
from topomap.store.records import StoredLabel
from topomap.store.store import ORACLE_ANNOTATOR

if TYPE_CHECKING:
    import plotly.graph_objects as go  # type: ignore[import-untyped]  # no stubs
    from matplotlib.axes import Axes

logger = logging.getLogger(__name__)

CLASSES = (Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE)
"""Rows (human) and columns (model) of the confusion matrix, in this order."""


@dataclass(frozen=True, slots=True)
class ConfusionMatrix:
    """Human labels (rows) against model predictions (columns) on the edges both have."""

    counts: npt.NDArray[np.int64]
    """(2, 2) counts; index 0 traversable, 1 untraversable."""
    threshold: float
    """Probability at or above which the model says traversable."""

    @property
    def total(self) -> int:
        """Edges compared."""
        return int(self.counts.sum())

    @property
    def accuracy(self) -> float | None:
        """Share on the diagonal; None when nothing was compared."""
        return float(np.trace(self.counts) / self.total) if self.total else None

    @property
    def fp_rate(self) -> float | None:
        """Share of human-untraversable edges the model calls traversable (the dangerous error).

        None without human-untraversable edges.
        """
        untraversable = int(self.counts[1].sum())
        return float(self.counts[1, 0] / untraversable) if untraversable else None

    @property
    def balanced_accuracy(self) -> float | None:
        """Mean of the per-class recalls; None unless people gave both classes.

        Unlike :attr:`accuracy` it reads 0.5 for a model that calls every edge traversable.
        """
        rows = self.counts.sum(axis=1)
        if not (rows > 0).all():
            return None
        return float(np.mean(np.diag(self.counts) / rows))

    def to_dict(self) -> dict[str, object]:
        """JSON-ready: classes, counts (rows human, columns model) and the rates."""
        return {
            "classes": [c.value for c in CLASSES],
            "rows": "human",
            "columns": "model",
            "counts": self.counts.tolist(),
            "threshold": self.threshold,
            "accuracy": self.accuracy,
            "total": self.total,
            "fp_rate": self.fp_rate,
            "balanced_accuracy": self.balanced_accuracy,
        }

    @property
    def row_normalised(self) -> npt.NDArray[np.float64]:
        """(2, 2) per human class, the share of each model answer (rows sum to 1 or 0)."""
        rows = self.counts.sum(axis=1, keepdims=True)
        out: npt.NDArray[np.float64] = np.divide(
            self.counts, rows, out=np.zeros((2, 2)), where=rows > 0
        )
        return out


@dataclass(frozen=True, slots=True)
class Agreement:
    """Cohen's kappa between two annotators on the edges both labelled."""

    annotator_a: str
    annotator_b: str
    edges: int
    """Edges with a standing label by both."""
    observed: float | None
    """Share of those edges with the same label; None without common edges."""
    kappa: float | None
    """Cohen's kappa over traversable / untraversable / can't tell; None when undefined."""


@dataclass(frozen=True, slots=True)
class Review:
    """Everything ``topomap review`` reports for one map."""

    map: str
    model: str | None
    confusion: ConfusionMatrix | None
    """None without a model or predictions."""
    agreements: list[Agreement]
    labelled_edges: int
    annotators: list[str]

    def to_dict(self) -> dict[str, object]:
        """JSON-ready."""
        confusion = None if self.confusion is None else self.confusion.to_dict()
        return {
            "map": self.map,
            "model": self.model,
            "labelled_edges": self.labelled_edges,
            "annotators": self.annotators,
            "confusion": confusion,
            "agreement": [
                {
                    "annotators": [a.annotator_a, a.annotator_b],
                    "edges": a.edges,
                    "observed": a.observed,
                    "kappa": a.kappa,
                }
                for a in self.agreements
            ],
        }


def latest_by_annotator(labels: Sequence[StoredLabel]) -> dict[str, dict[int, Traversability]]:
    """Annotator -> edge -> their latest standing label (``labels`` oldest first)."""
    out: dict[str, dict[int, Traversability]] = {}
    for label in labels:
        out.setdefault(label.annotator, {})[label.edge_index] = label.state
    return out


def human_majority(labels: Sequence[StoredLabel]) -> dict[int, Traversability]:
    """Edge -> majority of the humans' latest labels ("can't tell" abstains; tie untraversable).

    Matches the store's resolution; the oracle is left out.
    """
    return majority(
        latest_labels(
            (label.edge_index, label.annotator, label.state)
            for label in labels
            if label.annotator != ORACLE_ANNOTATOR
        )
    )


def confusion_matrix(
    human: Mapping[int, Traversability],
    model_probabilities: Mapping[int, float],
    threshold: float = 0.5,
) -> ConfusionMatrix:
    """Human state against ``probability >= threshold`` on the edges with both."""
    counts = np.zeros((2, 2), np.int64)
    for edge, state in human.items():
        if state not in CLASSES or edge not in model_probabilities:
            continue
        row = CLASSES.index(state)
        col = 0 if model_probabilities[edge] >= threshold else 1
        counts[row, col] += 1
    return ConfusionMatrix(counts, threshold)


def cohen_kappa(
    a: Mapping[int, Traversability], b: Mapping[int, Traversability]
) -> tuple[int, float | None, float | None]:
    """(common edges, observed agreement, kappa) of two annotators' labels.

    Kappa is (p_o - p_e) / (1 - p_e); when both used one and the same class on every common
    edge (p_e = 1) it is 1, and it is None without common edges.
    """
    common = sorted(set(a) & set(b))
    if not common:
        return 0, None, None
    pairs = [(a[e], b[e]) for e in common]
    n = len(pairs)
    observed = sum(1 for x, y in pairs if x is y) / n
    count_a = Counter(x for x, _ in pairs)
    count_b = Counter(y for _, y in pairs)
    expected = sum(count_a[c] * count_b[c] for c in Traversability) / (n * n)
    if expected >= 1.0:
        return n, observed, 1.0 if observed >= 1.0 else 0.0
    return n, observed, (observed - expected) / (1.0 - expected)


def build_review(
    map_name: str,
    labels: Sequence[StoredLabel],
    model: str | None = None,
    model_probabilities: Mapping[int, float] | None = None,
    threshold: float = 0.5,
) -> Review:
    """The review of one map's labels (and a model's edge predictions, when given)."""
    per_annotator = latest_by_annotator(labels)
    humans = sorted(a for a in per_annotator if a != ORACLE_ANNOTATOR)
    agreements = []
    for first, second in itertools.combinations(humans, 2):
        n, observed, kappa = cohen_kappa(per_annotator[first], per_annotator[second])
        agreements.append(Agreement(first, second, n, observed, kappa))
    majority = human_majority(labels)
    confusion = (
        confusion_matrix(majority, model_probabilities, threshold)
        if model_probabilities is not None
        else None
    )
    return Review(
        map=map_name,
        model=model,
        confusion=confusion,
        agreements=agreements,
        labelled_edges=len(majority),
        annotators=humans,
    )


def _title(review: Review) -> str:
    assert review.confusion is not None  # callers check
    accuracy = review.confusion.accuracy
    shown = "n/a" if accuracy is None else f"{accuracy:.1%}"
    return f"{review.map}: human vs {review.model} ({review.confusion.total} edges, {shown})"


def save_review(review: Review, out_dir: Path) -> list[Path]:
    """Write ``review.json`` and, with a confusion matrix, ``confusion.png`` into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    json_path = out_dir / "review.json"
    json_path.write_text(json.dumps(review.to_dict(), indent=2) + "\n")
    written.append(json_path)
    if review.confusion is not None:
        import matplotlib as mpl

        mpl.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(4.5, 4.0), dpi=120)
        draw_confusion(ax, review.confusion, f"model {review.model}", _title(review))
        fig.tight_layout()
        png_path = out_dir / "confusion.png"
        fig.savefig(png_path)
        plt.close(fig)
        written.append(png_path)
    logger.info("wrote review of map %r to %s", review.map, out_dir)
    return written


def draw_confusion(ax: Axes, confusion: ConfusionMatrix, xlabel: str, title: str) -> None:
    """Draw one confusion matrix on a matplotlib axis: row shares, counts in brackets."""
    names = [c.value for c in CLASSES]
    share = confusion.row_normalised
    ax.imshow(share, cmap="Blues", vmin=0.0, vmax=1.0)
    for i, j in itertools.product(range(2), range(2)):
        ax.text(
            j,
            i,
            f"{share[i, j]:.2f}\n({confusion.counts[i, j]})",
            ha="center",
            va="center",
            color="white" if share[i, j] > 0.5 else "black",
        )
    ax.set_xticks([0, 1], names)
    ax.set_yticks([0, 1], names)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("human")
    ax.set_title(title, fontsize=8)


def confusion_heatmap(confusion: ConfusionMatrix, *, show_scale: bool = True) -> go.Heatmap:
    """A plotly heat map trace of one confusion matrix: row shares, counts in brackets."""
    import plotly.graph_objects as go

    names = [c.value for c in CLASSES]
    share = confusion.row_normalised
    text = [[f"{share[i, j]:.2f} ({confusion.counts[i, j]})" for j in range(2)] for i in range(2)]
    # plotly draws the first row at the bottom; flip so human traversable is the top row, as in
    # the PNG (viser's plotly ignores yaxis autorange="reversed")
    return go.Heatmap(
        z=share[::-1],
        x=[f"model {n}" for n in names],
        y=[f"human {n}" for n in names][::-1],
        text=text[::-1],
        texttemplate="%{text}",
        colorscale="Blues",
        zmin=0.0,
        zmax=1.0,
        showscale=show_scale,
    )


def review_figure(review: Review) -> go.Figure:
    """A plotly heat map of the confusion matrix (an empty figure without one)."""
    import plotly.graph_objects as go

    if review.confusion is None:
        fig = go.Figure()
        fig.update_layout(title="no model predictions to compare with")
        return fig
    fig = go.Figure(confusion_heatmap(review.confusion))
    fig.update_layout(title=_title(review))
    return fig


def describe_agreement(review: Review) -> str:
    """Markdown lines of the pairwise kappas."""
    if not review.agreements:
        return "Cohen's κ: needs two annotators."
    lines = ["| annotators | edges | agreement | κ |", "| --- | --- | --- | --- |"]
    for a in review.agreements:
        observed = "–" if a.observed is None else f"{a.observed:.2f}"
        kappa = "–" if a.kappa is None else f"{a.kappa:.2f}"
        lines.append(f"| {a.annotator_a} / {a.annotator_b} | {a.edges} | {observed} | {kappa} |")
    return "\n".join(lines)


def describe_kappas(review: Review) -> str:
    """Plain-text lines of the pairwise kappas (as ``topomap review`` prints them)."""
    if not review.agreements:
        return "  Cohen's kappa: needs two annotators"
    lines = []
    for a in review.agreements:
        observed = "n/a" if a.observed is None else f"{a.observed:.2f}"
        kappa = "n/a" if a.kappa is None else f"{a.kappa:.2f}"
        lines.append(
            f"  {a.annotator_a} / {a.annotator_b}: {a.edges} common edges, "
            f"agreement {observed}, kappa {kappa}"
        )
    return "\n".join(lines)


__all__ = [
    "CLASSES",
    "Agreement",
    "ConfusionMatrix",
    "Review",
    "build_review",
    "cohen_kappa",
    "confusion_heatmap",
    "confusion_matrix",
    "describe_agreement",
    "describe_kappas",
    "draw_confusion",
    "human_majority",
    "latest_by_annotator",
    "review_figure",
    "save_review",
]
