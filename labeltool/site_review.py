"""Per-site confusion matrices of a model against people's labels (the paper's Fig. 5).

Each site pools the maps recorded there: on every map, the people's majority label of an edge
(:func:`labeltool.review.human_majority`, the oracle left out) meets the model's edge
probability at a threshold, and the site's matrix is the sum over its maps.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from labeltool.review import (
    CLASSES,
    ConfusionMatrix,
    confusion_heatmap,
    confusion_matrix,
    draw_confusion,
    human_majority,
)
from topomap.store.records import MapInfo
from topomap.store.store import Store

if TYPE_CHECKING:
    import plotly.graph_objects as go  # type: ignore[import-untyped]  # no stubs

logger = logging.getLogger(__name__)

SITES_JSON = "sites.json"
"""The per-site matrices ``save_site_confusions`` writes."""
SITES_PNG = "confusion-by-site.png"
"""One matrix per site, side by side."""


@dataclass(frozen=True, slots=True)
class SiteConfusion:
    """One site's matrix: people (rows) against the model (columns), pooled over its maps."""

    site: str
    maps: tuple[str, ...]
    """The maps pooled, by name."""
    confusion: ConfusionMatrix

    def to_dict(self) -> dict[str, object]:
        """JSON-ready: the site, its maps and the matrix with its rates."""
        return {"site": self.site, "maps": list(self.maps), **self.confusion.to_dict()}

    def headline(self) -> str:
        """One line: edges, accuracy, FP rate and balanced accuracy."""
        c = self.confusion
        return (
            f"site {self.site} (maps {', '.join(self.maps)}): {c.total} edges, "
            f"accuracy {_percent(c.accuracy)}, FP rate {_percent(c.fp_rate)}, "
            f"balanced accuracy {_fraction(c.balanced_accuracy)}"
        )


def _percent(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.1%}"


def _fraction(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f}"


def site_confusions(
    store: Store, maps: Sequence[MapInfo], model: str, threshold: float = 0.5
) -> list[SiteConfusion]:
    """The matrix of each site of ``maps`` (sites by name), from the store's labels.

    Raises:
        StoreError: ``model`` is not in the store; the message lists the models present.
    """
    by_site: dict[str, list[MapInfo]] = {}
    for info in maps:
        by_site.setdefault(info.site, []).append(info)
    out = []
    for site in sorted(by_site):
        infos = sorted(by_site[site], key=lambda m: m.name)
        counts = np.zeros((2, 2), np.int64)
        for info in infos:
            human = human_majority(store.labels(info.id))
            counts += confusion_matrix(
                human, store.edge_predictions(info.id, model), threshold
            ).counts
        out.append(
            SiteConfusion(site, tuple(m.name for m in infos), ConfusionMatrix(counts, threshold))
        )
    return out


def describe_site_confusions(sites: Sequence[SiteConfusion], model: str) -> str:
    """Plain text: per site a headline and the counts, rows human, columns model."""
    if not sites:
        return f"model {model}: no maps"
    names = [c.value for c in CLASSES]
    width = max(len(f"human {n}") for n in names)
    header = " " * (width + 2) + "  ".join(f"{'model ' + n:>19}" for n in names)
    lines = []
    for s in sites:
        lines += [s.headline(), header]
        for i, name in enumerate(names):
            cells = "  ".join(f"{int(s.confusion.counts[i, j]):>19}" for j in range(2))
            lines.append(f"  {'human ' + name:<{width}}{cells}")
    threshold = sites[0].confusion.threshold
    return f"model {model}, threshold {threshold:.2f} (rows human, columns model)\n" + "\n".join(
        lines
    )


def site_confusion_markdown(sites: Sequence[SiteConfusion], model: str) -> str:
    """A markdown table, one row per site: edges, the four counts and the rates."""
    if not sites:
        return f"Model {model}: no maps."
    lines = [
        f"Model **{model}** against people's labels (threshold "
        f"{sites[0].confusion.threshold:.2f}; TT = human traversable, model traversable, …)",
        "",
        "| site | maps | edges | TT | TU | UT | UU | accuracy | FP rate | balanced acc. |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for s in sites:
        c = s.confusion
        (tt, tu), (ut, uu) = c.counts.tolist()
        lines.append(
            f"| {s.site} | {', '.join(s.maps)} | {c.total} | {tt} | {tu} | {ut} | {uu} | "
            f"{_percent(c.accuracy)} | {_percent(c.fp_rate)} | {_fraction(c.balanced_accuracy)} |"
        )
    return "\n".join(lines)


def site_confusion_figure(sites: Sequence[SiteConfusion], model: str) -> go.Figure:
    """Plotly heat maps side by side, one per site (an empty figure without sites)."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots  # type: ignore[import-untyped]  # no stubs

    if not sites:
        fig = go.Figure()
        fig.update_layout(title=f"model {model}: no maps")
        return fig
    fig = make_subplots(
        rows=1,
        cols=len(sites),
        subplot_titles=[f"{s.site} ({s.confusion.total})" for s in sites],
        horizontal_spacing=0.25 / len(sites),
    )
    for k, s in enumerate(sites):
        fig.add_trace(confusion_heatmap(s.confusion, show_scale=False), row=1, col=k + 1)
        fig.update_yaxes(showticklabels=k == 0, row=1, col=k + 1)
    fig.update_layout(title=f"people vs model {model}, per site")
    return fig


def save_site_confusions(sites: Sequence[SiteConfusion], model: str, out_dir: Path) -> list[Path]:
    """Write :data:`SITES_JSON` and, with any site, :data:`SITES_PNG` into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    json_path = out_dir / SITES_JSON
    json_path.write_text(
        json.dumps({"model": model, "sites": [s.to_dict() for s in sites]}, indent=2) + "\n"
    )
    written = [json_path]
    if sites:
        import matplotlib as mpl

        mpl.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(
            1, len(sites), figsize=(3.6 * len(sites), 3.6), dpi=120, squeeze=False
        )
        for ax, s in zip(axes[0], sites, strict=True):
            title = (
                f"{s.site}: {s.confusion.total} edges, FP {_percent(s.confusion.fp_rate)}, "
                f"bal. acc. {_fraction(s.confusion.balanced_accuracy)}"
            )
            draw_confusion(ax, s.confusion, f"model {model}", title)
        fig.tight_layout()
        png_path = out_dir / SITES_PNG
        fig.savefig(png_path)
        plt.close(fig)
        written.append(png_path)
    logger.info("wrote the per-site confusion of model %r to %s", model, out_dir)
    return written


__all__ = [
    "SITES_JSON",
    "SITES_PNG",
    "SiteConfusion",
    "describe_site_confusions",
    "save_site_confusions",
    "site_confusion_figure",
    "site_confusion_markdown",
    "site_confusions",
]
