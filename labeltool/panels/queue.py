"""The control panel: annotator, map (by site) and queue choice, and the review tab."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import viser

from topomap.queue import QueueKind
from topomap.store.records import MapInfo

logger = logging.getLogger(__name__)


def map_choice(info: MapInfo) -> str:
    """How a map appears in the map dropdown: ``site / name``."""
    return f"{info.site} / {info.name}"


@dataclass(frozen=True, slots=True)
class QueuePanel:
    """Handles of one client's control panel."""

    annotator: viser.GuiTextHandle
    site: viser.GuiDropdownHandle[str]
    map: viser.GuiDropdownHandle[str]
    queue: viser.GuiDropdownHandle[str]
    model: viser.GuiTextHandle
    review_plot: viser.GuiPlotlyHandle
    review_text: viser.GuiMarkdownHandle
    refresh_review: viser.GuiButtonHandle


def build_queue_panel(
    client: viser.ClientHandle,
    maps: list[MapInfo],
    current: MapInfo,
    annotator: str,
    queue: QueueKind,
    model: str | None,
) -> QueuePanel:
    """Add the controls to a client's main panel (call only once it is authorised)."""
    import plotly.graph_objects as go  # type: ignore[import-untyped]  # no stubs

    gui = client.gui
    sites = sorted({m.site for m in maps})
    with gui.add_folder("Labeling"):
        annotator_handle = gui.add_text("Annotator", initial_value=annotator)
        site = gui.add_dropdown("Site", sites, initial_value=current.site)
        map_handle = gui.add_dropdown(
            "Map",
            [map_choice(m) for m in maps if m.site == current.site],
            initial_value=map_choice(current),
        )
        queue_handle = gui.add_dropdown(
            "Queue", [q.value for q in QueueKind], initial_value=queue.value
        )
        model_handle = gui.add_text("Model", initial_value=model or "")
    with gui.add_folder("Review", expand_by_default=False):
        review_plot = gui.add_plotly(go.Figure(), aspect=1.0)
        review_text = gui.add_markdown("")
        refresh = gui.add_button("Refresh review")
    return QueuePanel(
        annotator_handle, site, map_handle, queue_handle, model_handle, review_plot,
        review_text, refresh,
    )  # fmt: skip


__all__ = ["QueuePanel", "build_queue_panel", "map_choice"]
