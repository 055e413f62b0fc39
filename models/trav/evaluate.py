"""Metrics of Trav_θ: accuracy, F1, false-positive rate and confusion, image and edge level.

"Positive" is traversable. A false positive (an untraversable edge called traversable) sends the
robot into danger, so the false-positive rate FP / (FP + TN) is reported beside accuracy and F1.
Edge level follows Definition 2: an edge is predicted traversable when any image of either end
predicts its other end traversable, i.e. its probability is the maximum over its images.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from topomap.model import combine_image_probabilities

logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class BinaryMetrics:
    """Classification quality over n samples (or edges)."""

    n: int
    accuracy: float
    f1: float
    fp_rate: float
    """FP / (FP + TN): share of untraversable ones called traversable (0 when there are none)."""
    confusion: tuple[tuple[int, int], tuple[int, int]]
    """[[TN, FP], [FN, TP]]: rows true untraversable/traversable, columns predicted."""

    @property
    def balanced_accuracy(self) -> float:
        """Mean of the true-positive and true-negative rates (0.5 for a constant guess)."""
        (tn, fp), (fn, tp) = self.confusion
        tpr = tp / (tp + fn) if tp + fn else 0.0
        tnr = tn / (tn + fp) if tn + fp else 0.0
        return (tpr + tnr) / 2

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form."""
        return {
            "n": self.n,
            "fp_rate": self.fp_rate,
            "balanced_accuracy": self.balanced_accuracy,
            "accuracy": self.accuracy,
            "f1": self.f1,
            "confusion": [list(self.confusion[0]), list(self.confusion[1])],
        }


def binary_metrics(
    labels: npt.NDArray[np.int64], predicted: npt.NDArray[np.int64]
) -> BinaryMetrics:
    """Metrics of predictions against labels (both (S,) of 0/1)."""
    labels = np.asarray(labels).astype(bool)
    predicted = np.asarray(predicted).astype(bool)
    tp = int(np.sum(labels & predicted))
    tn = int(np.sum(~labels & ~predicted))
    fp = int(np.sum(~labels & predicted))
    fn = int(np.sum(labels & ~predicted))
    n = len(labels)
    return BinaryMetrics(
        n=n,
        accuracy=(tp + tn) / n if n else 0.0,
        f1=2 * tp / (2 * tp + fp + fn) if tp + fp + fn else 0.0,
        fp_rate=fp / (fp + tn) if fp + tn else 0.0,
        confusion=((tn, fp), (fn, tp)),
    )


def edge_keys(
    maps: npt.NDArray[np.generic], edge_index: npt.NDArray[np.int64]
) -> npt.NDArray[np.int64]:
    """(S,) one id per (map, edge) pair: edge indices restart at 0 in every map.

    Samples of several maps (a validation split) must be keyed by both before
    :func:`edge_level` combines them, or edge 7 of one map merges with edge 7 of another.

    Args:
        maps: (S,) map name of each sample.
        edge_index: (S,) edge index of each sample within its map.
    """
    _, map_id = np.unique(np.asarray(maps).astype(str), return_inverse=True)
    pairs = np.stack([map_id.astype(np.int64), np.asarray(edge_index, dtype=np.int64)], axis=1)
    _, keys = np.unique(pairs, axis=0, return_inverse=True)
    return keys.reshape(-1).astype(np.int64)


def edge_level(
    edge_index: npt.NDArray[np.int64],
    labels: npt.NDArray[np.int64],
    probabilities: npt.NDArray[np.float64],
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """Image-level samples combined per edge by Definition 2.

    Probabilities combine by :func:`topomap.model.combine_image_probabilities`. Labels combine
    the same way: an edge is traversable when any of its images is, so samples with image-level
    labels (Definition 1; they can differ between the images of one edge) give the edge the
    label :func:`topomap.model.combine_image_level` gives it.

    Args:
        edge_index: (S,) edge of each sample.
        labels: (S,) each sample's label (its image's own, or its edge's).
        probabilities: (S,) image-level probability of traversable.

    Returns:
        edges (E,) ascending, their labels (E,): the maximum over images, and probabilities
        (E,): the maximum over images.
    """
    edges, best = combine_image_probabilities(edge_index, probabilities)
    _, best_label = combine_image_probabilities(edge_index, np.asarray(labels, dtype=np.float64))
    return edges, best_label.astype(np.int64), best


@dataclass(frozen=True, slots=True)
class MapEvaluation:
    """Trav_θ on one map."""

    map: str
    image: BinaryMetrics
    edge: BinaryMetrics
    by_target: dict[str, BinaryMetrics] | None = None
    """Edge level apart for edges to a ``visited`` node and to a ``frontier`` node (where
    the samples say which)."""

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form.

        Edge-level metrics at the top, image-level under 'image', and the edges by the kind of
        their target under 'by_target'.
        """
        out = {"map": self.map} | self.edge.to_dict() | {"image": self.image.to_dict()}
        if self.by_target is not None:
            out["by_target"] = {kind: m.to_dict() for kind, m in self.by_target.items()}
        return out


def evaluate_samples(
    map_name: str,
    edge_index: npt.NDArray[np.int64],
    labels: npt.NDArray[np.int64],
    probabilities: npt.NDArray[np.float64],
    threshold: float = 0.5,
    target_is_frontier: npt.NDArray[np.bool_] | None = None,
) -> MapEvaluation:
    """Image- and edge-level metrics of one map's samples at a probability threshold.

    With ``target_is_frontier`` (S,), the edge level is also given apart for frontier edges
    (an edge whose samples' target is a frontier node) and the others.
    """
    image = binary_metrics(labels, (probabilities >= threshold).astype(np.int64))
    edges, edge_labels, edge_probs = edge_level(edge_index, labels, probabilities)
    predicted = (edge_probs >= threshold).astype(np.int64)
    edge = binary_metrics(edge_labels, predicted)
    by_target = None
    if target_is_frontier is not None:
        is_frontier = np.zeros(len(edges), dtype=bool)
        np.logical_or.at(
            is_frontier, np.searchsorted(edges, edge_index), np.asarray(target_is_frontier, bool)
        )
        by_target = {
            kind: binary_metrics(edge_labels[mask], predicted[mask])
            for kind, mask in (("visited", ~is_frontier), ("frontier", is_frontier))
        }
    return MapEvaluation(map_name, image, edge, by_target)


def save_evaluation(evaluation: MapEvaluation, folder: Path) -> tuple[Path, Path]:
    """Write ``<map>.json`` and ``<map>.png`` (both confusion matrices, as the paper's Fig. 5)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    json_path = folder / f"{evaluation.map}.json"
    json_path.write_text(json.dumps(evaluation.to_dict(), indent=2))
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.6))
    for ax, (title, metrics) in zip(
        axes, (("edges", evaluation.edge), ("images", evaluation.image)), strict=True
    ):
        matrix = np.array(metrics.confusion, dtype=np.float64)
        rows = matrix.sum(axis=1, keepdims=True)
        share = np.divide(matrix, rows, out=np.zeros_like(matrix), where=rows > 0)
        ax.imshow(share, cmap="Blues", vmin=0.0, vmax=1.0)
        for i in range(2):
            for j in range(2):
                ax.text(
                    j,
                    i,
                    f"{int(matrix[i, j])}\n{share[i, j]:.0%}",
                    ha="center",
                    va="center",
                    color="white" if share[i, j] > 0.5 else "black",
                )
        ax.set_xticks([0, 1], ["untrav.", "trav."])
        ax.set_yticks([0, 1], ["untrav.", "trav."])
        ax.set_xlabel("predicted")
        ax.set_ylabel("labelled")
        ax.set_title(
            f"{evaluation.map} {title}: acc {metrics.accuracy:.1%}, FP {metrics.fp_rate:.1%}"
        )
    fig.tight_layout()
    png_path = folder / f"{evaluation.map}.png"
    fig.savefig(png_path, dpi=100)
    plt.close(fig)
    return json_path, png_path


def roc_auc(labels: npt.NDArray[np.int64], probabilities: npt.NDArray[np.float64]) -> float:
    """Area under the ROC curve: the chance that a traversable sample outranks an untraversable.

    Threshold-free, so it measures the ranking that any FP-limited threshold then cuts (ties
    count half). 0.5 when either class is absent.

    Args:
        labels: (S,) 1 traversable, 0 untraversable.
        probabilities: (S,) predicted probability traversable.
    """
    from scipy.stats import rankdata

    positive = np.asarray(labels) == 1
    n_pos, n_neg = int(positive.sum()), int((~positive).sum())
    if n_pos == 0 or n_neg == 0:
        return 0.5
    ranks = rankdata(np.asarray(probabilities, dtype=np.float64))
    return float((ranks[positive].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def threshold_for_fp_rate(
    labels: npt.NDArray[np.int64],
    probabilities: npt.NDArray[np.float64],
    max_fp_rate: float,
    floor: float = 0.5,
) -> float:
    """The lowest threshold >= ``floor`` whose false-positive rate is at most ``max_fp_rate``.

    Chosen on validation maps, it trades false negatives (cheap: the planner finds another
    edge) for false positives (costly: the robot is sent into danger).

    Args:
        labels: (S,) 1 traversable, 0 untraversable.
        probabilities: (S,) predicted probability traversable.
        max_fp_rate: Largest acceptable FP / (FP + TN).
        floor: Never return less than this.
    """
    negatives = np.sort(np.asarray(probabilities)[np.asarray(labels) == 0])[::-1]
    allowed = int(np.floor(max_fp_rate * len(negatives)))
    if allowed >= len(negatives):
        return floor
    # Every negative above the (allowed+1)-th largest may pass; that one must not.
    return float(max(floor, np.nextafter(negatives[allowed], np.inf)))


def fp_rate_at_recall(
    labels: npt.NDArray[np.int64], probabilities: npt.NDArray[np.float64], min_recall: float = 0.5
) -> float:
    """The lowest FP rate of any threshold that keeps at least ``min_recall`` of the positives.

    Raising the threshold only lowers the FP rate, so the best such threshold is the
    ``ceil(min_recall * P)``-th highest probability of a traversable sample. A model that
    separates the classes keeps half the traversable edges while calling few untraversable
    ones traversable; one that cannot calls many of them traversable at every such threshold.

    Args:
        labels: (S,) 1 traversable, 0 untraversable.
        probabilities: (S,) predicted probability traversable.
        min_recall: Share of the traversable samples a threshold must keep, in (0, 1].

    Returns:
        FP / (FP + TN) at that threshold; 0 when there are no untraversable samples, 1 when
        there are no traversable ones.
    """
    labels = np.asarray(labels)
    probabilities = np.asarray(probabilities, dtype=np.float64)
    positives = np.sort(probabilities[labels == 1])[::-1]
    negatives = probabilities[labels == 0]
    if len(negatives) == 0:
        return 0.0
    if len(positives) == 0:
        return 1.0
    keep = max(1, int(np.ceil(min_recall * len(positives))))
    threshold = positives[keep - 1]
    return float(np.mean(negatives >= threshold))
