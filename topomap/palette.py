"""The map palette: one set of colours and one legend for the labeling app, live view and PNGs.

Every picture of a topological map (the labeling app's 3D map, the explorer's live view and the
run report's ``map.png``) takes its colours from here, so an edge or a frontier node looks the
same wherever a user meets it. The colours are RGB tuples of 0..255 and were picked to read on
a white background (viser's light scene and matplotlib's figures): nothing is white or near it,
and the map's own colours are far from the viridis height colours of the visited nodes.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Literal, NamedTuple

import numpy as np
import numpy.typing as npt

from topomap.agreement import EdgeAgreement
from topomap.model import EdgeKind, Traversability

RGB = tuple[int, int, int]
"""A colour: red, green, blue, each 0..255."""

HEIGHT_COLOURMAP = "viridis"
"""matplotlib colour map of the visited nodes' height (low dark purple, high yellow)."""
FRONTIER_RGB: RGB = (230, 60, 230)
"""Frontier nodes: magenta, which no height colour comes near."""
DRIVEN_RGB: RGB = (31, 119, 180)
"""Driven edges (the robot's own track between consecutive nodes): blue."""
STATE_RGB: dict[Traversability, RGB] = {
    Traversability.TRAVERSABLE: (44, 160, 44),
    Traversability.UNTRAVERSABLE: (214, 39, 40),
    Traversability.UNKNOWN: (150, 150, 150),
}
"""Other edges by (resolved or human-labelled) state: green, red, grey."""
PREDICTED_RGB: dict[Traversability, RGB] = {
    Traversability.TRAVERSABLE: (140, 205, 140),
    Traversability.UNTRAVERSABLE: (235, 140, 140),
}
"""Edges whose state is only a model's prediction (the labeling app): the state colours, lighter."""
AGREEMENT_RGB: dict[EdgeAgreement, RGB] = {
    EdgeAgreement.AGREE: (0, 158, 100),
    EdgeAgreement.DISAGREE: (213, 94, 0),
    EdgeAgreement.ONLY_MODEL: (110, 60, 180),
    EdgeAgreement.ONLY_HUMAN: (140, 86, 75),
    EdgeAgreement.NEITHER: STATE_RGB[Traversability.UNKNOWN],
}
"""Other edges in the labeling app's agreement view (people's majority vs the model): bluish
green, vermillion, purple, brown, grey. Apart from the grey, none is a state colour, so the view
cannot be mistaken for the state view."""
SELECTED_EDGE_RGB: RGB = (20, 20, 20)
"""The edge being labelled, drawn thick over the others: black."""
NODE_A_RGB: RGB = (40, 110, 255)
"""The labelled edge's first node, in its panoramas and the map (the paper's Fig. 4): blue."""
NODE_B_RGB: RGB = (255, 205, 0)
"""The labelled edge's second node: yellow."""
ROBOT_RGB: RGB = (20, 20, 20)
"""The robot's commanded motion (live view): black."""
TRACK_RGB: RGB = (90, 90, 90)
"""The robot's track so far (live view, map PNG): dark grey."""
PLAN_RGB: RGB = (225, 140, 0)
"""The planned path and its waypoint (live view): amber."""
ZONE_RGB: RGB = (102, 102, 102)
"""The exploration zone's outline (map PNG): grey, dashed."""


class LegendEntry(NamedTuple):
    """One line of a map legend."""

    label: str
    """What is drawn, e.g. ``"driven edge"``."""
    colour: str
    """The colour's name as the legend text says it, e.g. ``"blue"``."""
    rgb: RGB
    shape: Literal["edge", "node"]
    """Whether it is drawn as a line or as a point."""


MAP_LEGEND: tuple[LegendEntry, ...] = (
    LegendEntry("driven edge", "blue", DRIVEN_RGB, "edge"),
    LegendEntry("traversable", "green", STATE_RGB[Traversability.TRAVERSABLE], "edge"),
    LegendEntry("untraversable", "red", STATE_RGB[Traversability.UNTRAVERSABLE], "edge"),
    LegendEntry("unknown", "grey", STATE_RGB[Traversability.UNKNOWN], "edge"),
    LegendEntry("frontier node", "magenta", FRONTIER_RGB, "node"),
)
"""What every map picture shows; visited nodes are coloured by height (:data:`HEIGHT_NOTE`)."""
HEIGHT_NOTE = f"visited nodes by height ({HEIGHT_COLOURMAP})"
"""The legend's last words, for the nodes that have no single colour."""
SELECTION_LEGEND: tuple[LegendEntry, ...] = (
    LegendEntry("current edge", "black", SELECTED_EDGE_RGB, "edge"),
    LegendEntry("node A", "blue", NODE_A_RGB, "node"),
    LegendEntry("node B", "yellow", NODE_B_RGB, "node"),
)
"""The labeling app's marks of the edge being labelled (in every view of its map)."""
LABELING_LEGEND: tuple[LegendEntry, ...] = (
    LegendEntry("model: traversable", "light green", PREDICTED_RGB[Traversability.TRAVERSABLE],
                "edge"),
    LegendEntry("model: untraversable", "light red", PREDICTED_RGB[Traversability.UNTRAVERSABLE],
                "edge"),
    *SELECTION_LEGEND,
)  # fmt: skip
"""What the labeling app adds to :data:`MAP_LEGEND`."""
AGREEMENT_LEGEND: tuple[LegendEntry, ...] = (
    LegendEntry("driven edge", "blue", DRIVEN_RGB, "edge"),
    LegendEntry("people and model agree", "bluish green",
                AGREEMENT_RGB[EdgeAgreement.AGREE], "edge"),
    LegendEntry("people and model disagree", "vermillion",
                AGREEMENT_RGB[EdgeAgreement.DISAGREE], "edge"),
    LegendEntry("only the model judged it", "purple",
                AGREEMENT_RGB[EdgeAgreement.ONLY_MODEL], "edge"),
    LegendEntry("only people judged it", "brown",
                AGREEMENT_RGB[EdgeAgreement.ONLY_HUMAN], "edge"),
    LegendEntry("nobody judged it", "grey", AGREEMENT_RGB[EdgeAgreement.NEITHER], "edge"),
    LegendEntry("frontier node", "magenta", FRONTIER_RGB, "node"),
    *SELECTION_LEGEND,
)  # fmt: skip
"""The labeling app's agreement view: replaces :data:`MAP_LEGEND` and :data:`LABELING_LEGEND`."""
RUN_LEGEND: tuple[LegendEntry, ...] = (
    LegendEntry("robot's command", "black", ROBOT_RGB, "edge"),
    LegendEntry("robot's track", "dark grey", TRACK_RGB, "edge"),
    LegendEntry("planned path and goal", "amber", PLAN_RGB, "edge"),
)
"""What the live view adds to :data:`MAP_LEGEND`."""


def hex_colour(rgb: RGB) -> str:
    """``'#rrggbb'`` of ``rgb``, as matplotlib and HTML take it."""
    r, g, b = rgb
    return f"#{r:02x}{g:02x}{b:02x}"


def legend_text(entries: Iterable[LegendEntry] = MAP_LEGEND) -> str:
    """One line: ``'driven edge blue · traversable green · … · visited nodes by height …'``."""
    return " · ".join([*(f"{e.label} {e.colour}" for e in entries), HEIGHT_NOTE])


def legend_markdown(entries: Iterable[LegendEntry] = MAP_LEGEND) -> str:
    """The legend as markdown with a coloured swatch per entry (viser renders the HTML)."""
    lines = [
        f'<span style="color:{hex_colour(e.rgb)}">{"━━" if e.shape == "edge" else "◆"}</span> '
        f"{e.label} ({e.colour})"
        for e in entries
    ]
    return "  \n".join([*lines, HEIGHT_NOTE])


def edge_rgb(
    edge_kinds: npt.NDArray[np.int8], edge_states: npt.NDArray[np.int8]
) -> npt.NDArray[np.uint8]:
    """(E, 3) colour per edge: driven edges :data:`DRIVEN_RGB`, others by state.

    Args:
        edge_kinds: (E,) :class:`~topomap.model.EdgeKind` codes.
        edge_states: (E,) :class:`~topomap.model.Traversability` codes (resolved states).
    """
    table = [(state.code, rgb) for state, rgb in STATE_RGB.items()]
    return _coded_rgb(table, len(Traversability), edge_kinds, edge_states)


def agreement_rgb(
    edge_kinds: npt.NDArray[np.int8], agreement_codes: npt.NDArray[np.int8]
) -> npt.NDArray[np.uint8]:
    """(E, 3) colour per edge in the agreement view: driven :data:`DRIVEN_RGB`, others by class.

    Classes take :data:`AGREEMENT_RGB`.

    Args:
        edge_kinds: (E,) :class:`~topomap.model.EdgeKind` codes.
        agreement_codes: (E,) :attr:`~topomap.agreement.EdgeAgreement.code` per edge (see
            :func:`topomap.agreement.classify_agreement`).
    """
    table = [(agreement.code, rgb) for agreement, rgb in AGREEMENT_RGB.items()]
    return _coded_rgb(table, len(EdgeAgreement), edge_kinds, agreement_codes)


def _coded_rgb(
    table: list[tuple[int, RGB]],
    size: int,
    edge_kinds: npt.NDArray[np.int8],
    codes: npt.NDArray[np.int8],
) -> npt.NDArray[np.uint8]:
    """(E, 3) colour of each edge's code (E,) by ``table`` (code, colour); driven edges blue."""
    lookup = np.zeros((size, 3), np.uint8)
    for code, rgb in table:
        lookup[code] = rgb
    colours: npt.NDArray[np.uint8] = lookup[codes.astype(np.int64)]
    colours[edge_kinds == EdgeKind.DRIVEN.code] = DRIVEN_RGB
    return colours


def height_rgb(z_m: npt.NDArray[np.float64]) -> npt.NDArray[np.uint8]:
    """(N, 3) colour of heights ``z_m`` (N,) on :data:`HEIGHT_COLOURMAP`, scaled to their range."""
    import matplotlib as mpl

    span = float(z_m.max() - z_m.min()) if len(z_m) else 0.0
    t = (z_m - z_m.min()) / span if span > 1e-9 else np.full(len(z_m), 0.5)
    colours: npt.NDArray[np.uint8] = (mpl.colormaps[HEIGHT_COLOURMAP](t)[:, :3] * 255).astype(
        np.uint8
    )
    return colours


__all__ = [
    "AGREEMENT_LEGEND",
    "AGREEMENT_RGB",
    "DRIVEN_RGB",
    "FRONTIER_RGB",
    "HEIGHT_COLOURMAP",
    "HEIGHT_NOTE",
    "LABELING_LEGEND",
    "MAP_LEGEND",
    "NODE_A_RGB",
    "NODE_B_RGB",
    "PLAN_RGB",
    "PREDICTED_RGB",
    "RGB",
    "ROBOT_RGB",
    "RUN_LEGEND",
    "SELECTED_EDGE_RGB",
    "SELECTION_LEGEND",
    "STATE_RGB",
    "TRACK_RGB",
    "ZONE_RGB",
    "LegendEntry",
    "agreement_rgb",
    "edge_rgb",
    "height_rgb",
    "hex_colour",
    "legend_markdown",
    "legend_text",
]
