"""Whether a trained Trav_θ can tell the classes apart on its validation maps: fit to drive.

Accuracy misleads on traversability data, where most edges are traversable: a model that calls
every edge traversable reads 94 % and sends the robot into every obstacle. Training therefore
judges the checkpointed epoch on its validation edges by two threshold-free tests and records
the verdict in stats.json (``fitness``, and its reasons in ``warnings``):

- its ROC AUC is at least :data:`MIN_AUC`, and
- some threshold that keeps at least half of the traversable edges calls at most
  :data:`MAX_FP_RATE_AT_HALF_RECALL` of the untraversable ones traversable.

A model that fails either is not fit to drive; the explorer warns when it loads one. Only JSON
is read here (no torch), so the explorer and ``topomap models`` can ask cheaply.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

MIN_AUC = 0.8
"""Below this validation ROC AUC the model ranks edges little better than chance."""
MAX_FP_RATE_AT_HALF_RECALL = 0.2
"""The FP rate that every threshold keeping half the traversable edges exceeds in an unfit
model."""
STATS_FILE = "stats.json"


@dataclass(frozen=True, slots=True)
class Fitness:
    """The verdict on one trained model."""

    is_fit: bool | None
    """True: both tests passed; False: one failed (not fit to drive); None: not judged."""
    auc: float | None
    """Validation edges' ROC AUC."""
    fp_rate_at_half_recall: float | None
    """Validation edges' lowest FP rate at a threshold keeping half the traversable ones."""
    reasons: tuple[str, ...]
    """Why it is unfit or was not judged (empty when fit)."""

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form (stats.json's ``fitness``)."""
        return {
            "is_fit": self.is_fit,
            "auc": self.auc,
            "fp_rate_at_half_recall": self.fp_rate_at_half_recall,
            "min_auc": MIN_AUC,
            "max_fp_rate_at_half_recall": MAX_FP_RATE_AT_HALF_RECALL,
            "reasons": list(self.reasons),
        }


def _class_counts(entry: Mapping[str, object]) -> tuple[int, int] | None:
    """(untraversable, traversable) validation edges of a history entry, if recorded."""
    edge = entry.get("val_edge")
    confusion = edge.get("confusion") if isinstance(edge, Mapping) else None
    if not isinstance(confusion, list) or len(confusion) != 2:
        return None
    (tn, fp), (fn, tp) = confusion
    return int(tn) + int(fp), int(fn) + int(tp)


def judge_fitness(best: Mapping[str, object] | None) -> Fitness:
    """The verdict on the checkpointed epoch from its training-history entry.

    Args:
        best: The history entry of the checkpointed epoch (None: there is none), with
            ``val_edge_auc``, ``val_edge_fp_rate_at_half_recall`` and ``val_edge``.
    """
    auc = best.get("val_edge_auc") if best else None
    fp = best.get("val_edge_fp_rate_at_half_recall") if best else None
    if best is None or not isinstance(auc, int | float):
        return Fitness(None, None, None, ("not validated: training had no validation maps",))
    counts = _class_counts(best)
    if counts is not None and min(counts) == 0:
        missing = "untraversable" if counts[0] == 0 else "traversable"
        return Fitness(
            None,
            float(auc),
            None,
            (f"not judged: the validation maps have no {missing} edges",),
        )
    reasons: list[str] = []
    if auc < MIN_AUC:
        reasons.append(
            f"validation AUC {auc:.3f} < {MIN_AUC}: it ranks untraversable edges little "
            f"better than chance"
        )
    fp_rate = float(fp) if isinstance(fp, int | float) else None
    if fp_rate is not None and fp_rate > MAX_FP_RATE_AT_HALF_RECALL:
        reasons.append(
            f"validation FP rate {fp_rate:.1%} > {MAX_FP_RATE_AT_HALF_RECALL:.0%} at every "
            f"threshold that keeps half of the traversable edges"
        )
    return Fitness(not reasons, float(auc), fp_rate, tuple(reasons))


def unfit_reasons(stats: Mapping[str, object]) -> list[str] | None:
    """The reasons a checkpoint's stats.json judges it unfit to drive; None if it does not."""
    fitness = stats.get("fitness")
    if not isinstance(fitness, Mapping) or fitness.get("is_fit") is not False:
        return None
    reasons = fitness.get("reasons")
    return [str(r) for r in reasons] if isinstance(reasons, list) else []


def fitness_warning(checkpoint: Path) -> str | None:
    """A one-line warning when ``checkpoint``'s training judged it not fit to drive, else None.

    Args:
        checkpoint: A Trav_θ checkpoint folder (a missing or older stats.json says nothing).
    """
    path = checkpoint / STATS_FILE
    if not path.is_file():
        return None
    stats = json.loads(path.read_text())
    reasons = unfit_reasons(stats) if isinstance(stats, dict) else None
    if reasons is None:
        return None
    why = "; ".join(reasons) or "its validation failed"
    return (
        f"Trav_θ {checkpoint} is NOT FIT TO DRIVE: {why}. It cannot separate traversable "
        f"from untraversable edges; expect the robot to be sent into obstacles"
    )
