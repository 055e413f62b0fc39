"""The docked panel's "Confusion by site" tab: the chosen model against people, per site."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import viser

from labeltool.site_review import (
    SiteConfusion,
    site_confusion_figure,
    site_confusion_markdown,
)

logger = logging.getLogger(__name__)

TAB_NAME = "Confusion by site"
"""The tab's visible name (the UI's contract with users and browser tests)."""
REFRESH_NAME = "Refresh confusion"
NO_MODEL_TEXT = (
    "Choose a model (`--model NAME` or the Model box) to compare its predictions with "
    "people's labels, site by site."
)


@dataclass(frozen=True, slots=True)
class ConfusionTab:
    """Handles of one client's per-site confusion tab."""

    refresh: viser.GuiButtonHandle
    plot: viser.GuiPlotlyHandle
    table: viser.GuiMarkdownHandle

    def show(self, sites: list[SiteConfusion] | None, model: str | None) -> None:
        """Show the matrices of ``model`` (or say that a model is needed)."""
        if model is None or sites is None:
            self.table.content = NO_MODEL_TEXT
            return
        self.plot.figure = site_confusion_figure(sites, model)
        self.table.content = site_confusion_markdown(sites, model)


def build_confusion_tab(client: viser.ClientHandle, panel: viser.PanelHandle) -> ConfusionTab:
    """Add the tab to a client's docked panel (call only once it is authorised)."""
    import plotly.graph_objects as go  # type: ignore[import-untyped]  # no stubs

    gui = client.gui
    with panel.add_tab(TAB_NAME):
        refresh = gui.add_button(REFRESH_NAME)
        table = gui.add_markdown(f"Press {REFRESH_NAME} to count the chosen model's matrices.")
        plot = gui.add_plotly(go.Figure(), aspect=0.45)  # viser draws height = width * aspect
    return ConfusionTab(refresh, plot, table)


__all__ = ["NO_MODEL_TEXT", "REFRESH_NAME", "TAB_NAME", "ConfusionTab", "build_confusion_tab"]
