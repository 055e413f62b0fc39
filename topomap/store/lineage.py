"""The store's models with their lineage and headline metrics, as ``topomap models`` lists them.

A model row names its checkpoint folder; its metrics come from that folder's ``stats.json`` and
``metrics.json`` when the folder is reachable from here, else from the ``metrics`` the model
was registered with (in its config). Only JSON is read: no model is loaded.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

from topomap.errors import StoreError
from topomap.store.records import ModelInfo

logger = logging.getLogger(__name__)

STATS_FILE = "stats.json"
METRICS_FILE = "metrics.json"

Metrics = dict[str, float | bool | None]
"""Headline metric name -> value (see :func:`headline_metrics`)."""


@dataclass(frozen=True, slots=True)
class ModelSummary:
    """One registered model: where it comes from and how well it did on validation."""

    model: ModelInfo
    metrics: Metrics
    metrics_source: str
    """``folder`` (read from its checkpoint folder), ``store`` (registered) or ``none``."""

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form."""
        m = self.model
        return {
            "name": m.name,
            "kind": m.kind,
            "parent": m.parent,
            "label_snapshot_id": m.label_snapshot_id,
            "path": m.path,
            "created_ns": m.created_ns,
            "metrics": self.metrics,
            "metrics_source": self.metrics_source,
        }


def _json_object(path: Path) -> dict[str, object]:
    """A JSON file's object, or {} when the file is missing, unreadable or not an object."""
    if not path.is_file():
        return {}
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        logger.warning("%s: cannot read its metrics (%s)", path, err)
        return {}
    return value if isinstance(value, dict) else {}


def _section(value: object, *keys: str) -> dict[str, object]:
    """``value[keys[0]][keys[1]]...`` where each is an object, else {}."""
    for key in keys:
        value = value.get(key) if isinstance(value, dict) else None
    return value if isinstance(value, dict) else {}


def _number(value: object) -> float | None:
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else None


def headline_metrics(stats: dict[str, object], metrics: dict[str, object]) -> Metrics:
    """The few numbers that say whether a model is any good, from a checkpoint's JSON files.

    Trav_θ: validation edges' FP rate, balanced accuracy and accuracy at the checkpoint's
    threshold, their ROC AUC, the threshold, and whether training judged it fit to drive.
    π_θ: the pooled closed-loop success rate of its validation sites. Missing ones are left
    out.

    Args:
        stats: The checkpoint's stats.json.
        metrics: Its metrics.json (shipped models), which wins where both give a number.
    """
    best = _section(stats, "best")
    at = _section(metrics, "val_at_threshold") or _section(best, "val_edge_at_threshold")
    out: Metrics = {
        "val_fp_rate": _number(at.get("fp_rate")),
        "val_balanced_accuracy": _number(at.get("balanced_accuracy")),
        "val_accuracy": _number(at.get("accuracy")),
        "val_auc": _number(metrics.get("val_edge_auc", best.get("val_edge_auc"))),
        "threshold": _number(metrics.get("threshold", stats.get("threshold"))),
        "val_success_rate": _number(_section(metrics, "validation", "pooled").get("success_rate")),
    }
    fit = _section(stats, "fitness").get("is_fit")
    if isinstance(fit, bool):
        out["is_fit_to_drive"] = fit
    return {k: v for k, v in out.items() if v is not None}


def folder_metrics(folder: Path) -> Metrics | None:
    """The headline metrics of a checkpoint folder's JSON files; None when it has neither."""
    stats = _json_object(folder / STATS_FILE)
    metrics = _json_object(folder / METRICS_FILE)
    return headline_metrics(stats, metrics) if stats or metrics else None


def summarise_model(model: ModelInfo) -> ModelSummary:
    """A model's lineage and metrics: from its folder if reachable, else as registered."""
    found = folder_metrics(Path(model.path))
    if found is not None:
        return ModelSummary(model, found, "folder")
    registered = model.config.get("metrics")
    if isinstance(registered, dict):
        kept: Metrics = {
            str(k): v
            for k, v in registered.items()
            if isinstance(v, bool) or _number(v) is not None
        }
        return ModelSummary(model, kept, "store")
    return ModelSummary(model, {}, "none")


def format_metrics(metrics: Metrics) -> str:
    """One short line: ``FP 4.9 %, bal. acc. 0.890, acc. 83.9 %, AUC 0.965, thr 0.845``."""
    parts: list[str] = []
    labels = (
        ("val_fp_rate", "FP {:.1%}"),
        ("val_balanced_accuracy", "bal. acc. {:.3f}"),
        ("val_accuracy", "acc. {:.1%}"),
        ("val_auc", "AUC {:.3f}"),
        ("threshold", "thr {:.3f}"),
        ("val_success_rate", "success {:.0%}"),
    )
    for key, text in labels:
        value = metrics.get(key)
        if isinstance(value, int | float) and not isinstance(value, bool):
            parts.append(text.format(value))
    if metrics.get("is_fit_to_drive") is False:
        parts.append("NOT FIT TO DRIVE")
    return ", ".join(parts) or "-"


def format_table(summaries: list[ModelSummary]) -> list[str]:
    """Text table of models: name, kind, parent, snapshot, metrics, path (one line each)."""
    rows = [("name", "kind", "parent", "snapshot", "metrics (validation)", "path")]
    for s in summaries:
        m = s.model
        snapshot = "-" if m.label_snapshot_id is None else str(m.label_snapshot_id)
        rows.append((m.name, m.kind, m.parent or "-", snapshot, format_metrics(s.metrics), m.path))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]) - 1)]
    return [
        "  ".join(cell.ljust(w) for cell, w in zip(row[:-1], widths, strict=True)) + "  " + row[-1]
        for row in rows
    ]


def model_named(models: list[ModelInfo], spec: str) -> str:
    """The store's name of the model that ``--model SPEC`` names.

    ``SPEC`` is a model's name in the store, or what ``predict trav --model`` takes: a
    checkpoint folder (or a shipped model's name, which is its folder's name). A folder names
    the model registered from that path, else the one named as ``predict trav`` names it (the
    folder's name) or as the explorer does (``trav:FOLDER``).

    Args:
        models: The store's models (``Store.list_models()``).
        spec: What the user gave.

    Raises:
        StoreError: no model matches; the message lists the store's models and says how to
            register one.
    """
    names = {m.name for m in models}
    if spec in names:
        return spec
    path = Path(spec).expanduser()
    if path.is_dir():
        wanted = path.resolve()
        for model in reversed(models):  # newest first
            if model.path and Path(model.path).expanduser().resolve() == wanted:
                return model.name
    for candidate in (path.name, f"trav:{path.name}"):
        if candidate in names:
            return candidate
    listed = ", ".join(sorted(names)) or "none"
    raise StoreError(
        f"--model {spec}: no such model in the store (models: {listed}); score the maps with "
        f"it first: topomap predict trav --db DB --model FOLDER"
    )
