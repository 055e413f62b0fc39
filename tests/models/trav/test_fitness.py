"""Whether a trained Trav_θ is fit to drive: AUC and FP rate at half recall, judged by hand."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from models.trav.evaluate import binary_metrics, fp_rate_at_recall
from models.trav.fitness import fitness_warning, judge_fitness


def _entry(
    auc: float, fp_half: float, negatives: int = 10, positives: int = 90
) -> dict[str, object]:
    return {
        "val_edge_auc": auc,
        "val_edge_fp_rate_at_half_recall": fp_half,
        "val_edge": {"confusion": [[negatives, 0], [0, positives]]},
    }


def test_fp_rate_at_recall_is_the_best_threshold_keeping_half_the_positives() -> None:
    rng = np.random.default_rng(5)
    labels = rng.integers(0, 2, 80)
    probs = rng.random(80)
    best = min(
        binary_metrics(labels, (probs >= t).astype(np.int64)).fp_rate
        for t in np.unique(probs)
        if np.mean(probs[labels == 1] >= t) >= 0.5
    )
    assert fp_rate_at_recall(labels, probs, 0.5) == pytest.approx(best)
    separable = np.array([0.1, 0.2, 0.8, 0.9])
    assert fp_rate_at_recall(np.array([0, 0, 1, 1]), separable) == 0.0
    assert fp_rate_at_recall(np.array([1, 1, 0, 0]), separable) == 1.0
    assert fp_rate_at_recall(np.ones(3, np.int64), np.ones(3)) == 0.0


def test_a_model_that_separates_the_classes_is_fit() -> None:
    fitness = judge_fitness(_entry(0.93, 0.05))
    assert fitness.is_fit is True and fitness.reasons == ()


def test_low_auc_or_high_fp_at_half_recall_is_unfit() -> None:
    low_auc = judge_fitness(_entry(0.57, 0.1))
    assert low_auc.is_fit is False and "AUC 0.570 < 0.8" in low_auc.reasons[0]
    many_fp = judge_fitness(_entry(0.85, 0.6))
    assert many_fp.is_fit is False
    assert "FP rate 60.0% > 20%" in many_fp.reasons[0] and "half" in many_fp.reasons[0]


def test_without_validation_or_negatives_fitness_is_not_judged() -> None:
    assert judge_fitness(None).is_fit is None
    assert "no validation" in judge_fitness({"val_edge_auc": None}).reasons[0]
    no_negatives = judge_fitness(_entry(0.5, 0.0, negatives=0))
    assert no_negatives.is_fit is None and "no untraversable" in no_negatives.reasons[0]


def test_fitness_warning_reads_the_checkpoint_stats(tmp_path: Path) -> None:
    assert fitness_warning(tmp_path) is None  # no stats.json: nothing to say
    unfit = judge_fitness(_entry(0.5, 0.9)).to_dict()
    (tmp_path / "stats.json").write_text(json.dumps({"fitness": unfit}))
    warning = fitness_warning(tmp_path)
    assert warning is not None and "NOT FIT TO DRIVE" in warning and "AUC 0.500" in warning
    fit = judge_fitness(_entry(0.95, 0.01)).to_dict()
    (tmp_path / "stats.json").write_text(json.dumps({"fitness": fit}))
    assert fitness_warning(tmp_path) is None
