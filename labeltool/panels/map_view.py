"""The global map in viser's 3D scene: nodes by height, edges by state or agreement, clicks."""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import viser

from topomap import palette
from topomap.agreement import EdgeAgreement, classify_agreement, count_agreement
from topomap.model import EdgeKind, NodeKind, TopoMap, Traversability

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

FRONTIER_RGB = palette.FRONTIER_RGB
"""Frontier nodes (:mod:`topomap.palette`, as in the live view and the map PNGs)."""
EDGE_RGB: dict[str, palette.RGB] = {
    "driven": palette.DRIVEN_RGB,
    "human traversable": palette.STATE_RGB[Traversability.TRAVERSABLE],
    "human untraversable": palette.STATE_RGB[Traversability.UNTRAVERSABLE],
    "model traversable": palette.PREDICTED_RGB[Traversability.TRAVERSABLE],
    "model untraversable": palette.PREDICTED_RGB[Traversability.UNTRAVERSABLE],
    "unknown": palette.STATE_RGB[Traversability.UNKNOWN],
}
"""Edge colour by where its state comes from (:mod:`topomap.palette`)."""
LEGEND_MARKDOWN = palette.legend_markdown((*palette.MAP_LEGEND, *palette.LABELING_LEGEND))
"""The map's legend in the control panel: the shared map legend plus the labeling marks."""
AGREEMENT_LEGEND_MARKDOWN = palette.legend_markdown(palette.AGREEMENT_LEGEND)
"""The legend of the agreement view (people's majority against the chosen model)."""
STATE_VIEW = "state"
"""Edge colours by state: people's labels, else the model's prediction (light), else unknown."""
AGREEMENT_VIEW = "agreement"
"""Edge colours by whether people's majority and the model agree."""
COLOURINGS = (STATE_VIEW, AGREEMENT_VIEW)
"""What the map's edge colours can mean (the "Edge colours" dropdown)."""
PICK_RADIUS_M = 0.6
"""A click selects the node or edge nearest the ray within this distance."""


def edge_sources(
    topo: TopoMap,
    human_states: Mapping[int, Traversability],
    model_probabilities: FloatArray | None,
) -> list[str]:
    """Per edge, a key of :data:`EDGE_RGB`: human label, then model prediction, else unknown.

    Args:
        topo: the map.
        human_states: edge index -> majority human state.
        model_probabilities: (E,) probability traversable, NaN where none.
    """
    out = []
    for e in range(topo.num_edges):
        if topo.edge_kinds[e] == EdgeKind.DRIVEN.code:
            out.append("driven")
        elif e in human_states and human_states[e] is not Traversability.UNKNOWN:
            out.append(f"human {human_states[e].value}")
        elif model_probabilities is not None and not np.isnan(model_probabilities[e]):
            out.append(
                "model traversable" if model_probabilities[e] >= 0.5 else "model untraversable"
            )
        else:
            out.append("unknown")
    return out


def height_colours(positions: FloatArray) -> npt.NDArray[np.uint8]:
    """(N, 3) RGB of each node's height (positions (N, 3)): :func:`topomap.palette.height_rgb`."""
    return palette.height_rgb(positions[:, 2])


def source_colours(sources: list[str]) -> npt.NDArray[np.uint8]:
    """(E, 3) RGB per edge of its state source (a key of :data:`EDGE_RGB`)."""
    return np.array([EDGE_RGB[s] for s in sources], np.uint8).reshape(-1, 3)


def _ray_point_distance(
    origin: FloatArray, direction: FloatArray, points: FloatArray
) -> FloatArray:
    """(N,) distance of each point (N, 3) from the ray (points behind the origin: inf)."""
    rel = points - origin
    along = rel @ direction
    perp = rel - along[:, None] * direction
    dist: FloatArray = np.where(along > 0, np.linalg.norm(perp, axis=1), np.inf)
    return dist


def _ray_segment_distance(
    origin: FloatArray, direction: FloatArray, a: FloatArray, b: FloatArray
) -> FloatArray:
    """(E,) closest distance between the ray and each segment a[i]-b[i] (E, 3), sampled."""
    t = np.linspace(0.0, 1.0, 9)
    best = np.full(len(a), np.inf)
    for s in t:
        best = np.minimum(best, _ray_point_distance(origin, direction, a + s * (b - a)))
    return best


@dataclass(frozen=True, slots=True)
class Pick:
    """What a click hit."""

    node: int | None
    edge: int | None


def pick(
    topo: TopoMap,
    ray_origin: FloatArray,
    ray_direction: FloatArray,
    radius_m: float = PICK_RADIUS_M,
) -> Pick:
    """The node, else the edge, nearest a click ray within ``radius_m`` (map-frame metres)."""
    direction = ray_direction / np.linalg.norm(ray_direction)
    if topo.num_nodes:
        d_nodes = _ray_point_distance(ray_origin, direction, topo.positions)
        nearest = int(np.argmin(d_nodes))
        if d_nodes[nearest] <= radius_m:
            return Pick(node=nearest, edge=None)
    if topo.num_edges:
        d_edges = _ray_segment_distance(
            ray_origin,
            direction,
            topo.positions[topo.edges[:, 0]],
            topo.positions[topo.edges[:, 1]],
        )
        nearest = int(np.argmin(d_edges))
        if d_edges[nearest] <= radius_m:
            return Pick(node=None, edge=nearest)
    return Pick(node=None, edge=None)


@dataclass(frozen=True, slots=True)
class MapView:
    """The scene handles of one client's map view."""

    client: viser.ClientHandle
    topo: TopoMap

    def draw(self, sources: list[str]) -> None:
        """(Re)draw nodes and edges coloured by state source (one entry per edge)."""
        self.draw_colours(source_colours(sources))

    def draw_colours(self, colours: npt.NDArray[np.uint8]) -> None:
        """(Re)draw nodes, and edges in the given (E, 3) colours."""
        scene = self.client.scene
        topo = self.topo
        visited = topo.node_kinds == NodeKind.VISITED.code
        scene.add_point_cloud(
            "/map/nodes",
            topo.positions[visited].astype(np.float32),
            height_colours(topo.positions)[visited],
            point_size=0.25,
            point_shape="circle",
        )
        if (~visited).any():
            scene.add_point_cloud(
                "/map/frontier",
                topo.positions[~visited].astype(np.float32),
                FRONTIER_RGB,
                point_size=0.35,
                point_shape="diamond",
            )
        if topo.num_edges:
            points = topo.positions[topo.edges].astype(np.float32)  # (E, 2, 3)
            scene.add_line_segments(
                "/map/edges",
                points,
                np.repeat(colours[:, None, :], 2, axis=1),
                thickness=2.0,
                thickness_units="screen",
            )

    def highlight(self, edge: int | None, *, move_camera: bool = True) -> None:
        """Mark the current edge (its ends in the panoramas' colours) and look at it."""
        scene = self.client.scene
        if edge is None:
            scene.add_line_segments("/current/edge", np.zeros((0, 2, 3)), palette.SELECTED_EDGE_RGB)
            return
        a, b = self.topo.edges[edge]
        pa, pb = self.topo.positions[a], self.topo.positions[b]
        lift = np.array([0.0, 0.0, 0.05])
        scene.add_line_segments(
            "/current/edge",
            np.array([[pa + lift, pb + lift]], np.float32),
            palette.SELECTED_EDGE_RGB,
            thickness=6.0,
            thickness_units="screen",
        )
        scene.add_icosphere("/current/a", radius=0.3, color=palette.NODE_A_RGB, position=pa + lift)
        scene.add_icosphere("/current/b", radius=0.3, color=palette.NODE_B_RGB, position=pb + lift)
        if move_camera:
            middle = (pa + pb) / 2.0
            self.client.camera.look_at = middle
            self.client.camera.position = middle + np.array([-6.0, -6.0, 8.0])


@dataclass(frozen=True, slots=True)
class MapLegend:
    """The control panel's map legend and the choice of what the edge colours mean."""

    colouring: viser.GuiDropdownHandle[str]
    """One of :data:`COLOURINGS`."""
    legend: viser.GuiMarkdownHandle
    summary: viser.GuiMarkdownHandle
    """Edges per agreement class (agreement view only)."""

    @property
    def is_agreement(self) -> bool:
        """Whether edges are coloured by agreement rather than by state."""
        return self.colouring.value == AGREEMENT_VIEW

    def show(self, counts: Mapping[EdgeAgreement, int] | None) -> None:
        """Show the legend of the chosen view (and, for agreement, the counts per class)."""
        if not self.is_agreement:
            self.legend.content = LEGEND_MARKDOWN
            self.summary.content = ""
            return
        self.legend.content = AGREEMENT_LEGEND_MARKDOWN
        self.summary.content = (
            "Edges: " + " · ".join(f"{a.value} {n}" for a, n in counts.items()) if counts else ""
        )


def build_map_legend(client: viser.ClientHandle) -> MapLegend:
    """Add the legend folder, with the view choice, to a client's control panel (once)."""
    with client.gui.add_folder("Map legend", expand_by_default=False):
        colouring = client.gui.add_dropdown("Edge colours", COLOURINGS, initial_value=STATE_VIEW)
        legend = client.gui.add_markdown(LEGEND_MARKDOWN)
        summary = client.gui.add_markdown("")
    return MapLegend(colouring, legend, summary)


def agreement_colours(
    topo: TopoMap,
    human_states: Mapping[int, Traversability],
    model_probabilities: FloatArray | None,
    threshold: float = 0.5,
) -> tuple[npt.NDArray[np.uint8], dict[EdgeAgreement, int]]:
    """(E, 3) colours of the agreement view and the edges per class (driven edges left out).

    Args:
        topo: the map.
        human_states: edge index -> majority human state.
        model_probabilities: (E,) probability traversable, NaN where none; None without a model.
        threshold: probability at or above which the model says traversable.
    """
    codes = classify_agreement(human_states, model_probabilities, topo.num_edges, threshold)
    counts = count_agreement(codes[topo.edge_kinds != EdgeKind.DRIVEN.code])
    return palette.agreement_rgb(topo.edge_kinds, codes), counts


def build_map_view(
    client: viser.ClientHandle, topo: TopoMap, on_pick: Callable[[Pick], None]
) -> MapView:
    """Set up the scene of one (authorised) client and route its clicks to ``on_pick``.

    The legend is the control panel's (:func:`build_map_legend`), built once per client.
    """
    client.scene.set_up_direction("+z")

    @client.scene.on_click()
    def _(event: viser.SceneClickEvent) -> None:
        hit = pick(topo, np.asarray(event.ray_origin), np.asarray(event.ray_direction))
        if hit.node is not None or hit.edge is not None:
            on_pick(hit)

    return MapView(client, topo)


__all__ = [
    "AGREEMENT_LEGEND_MARKDOWN",
    "AGREEMENT_VIEW",
    "COLOURINGS",
    "EDGE_RGB",
    "FRONTIER_RGB",
    "LEGEND_MARKDOWN",
    "STATE_VIEW",
    "MapLegend",
    "MapView",
    "Pick",
    "agreement_colours",
    "build_map_legend",
    "build_map_view",
    "edge_sources",
    "height_colours",
    "pick",
    "source_colours",
]
