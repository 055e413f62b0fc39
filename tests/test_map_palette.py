"""The labeling app, the live view and the map PNGs draw a map in the one palette."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from labeltool.panels import map_view
from robot import live_view
from robot.report import save_map_picture
from topomap import palette
from topomap.config import FrontierConfig
from topomap.frontiers import active_frontier_nodes
from topomap.model import EdgeKind, NodeKind, TopoMap, Traversability

REPO = Path(__file__).resolve().parents[1]
VIEWS = ("labeltool/panels/map_view.py", "robot/live_view.py", "robot/report.py")
RGB_TUPLE = re.compile(r"\((\d{1,3}), (\d{1,3}), (\d{1,3})\)")
NAMED_COLOUR = re.compile(r"#[0-9a-fA-F]{6}\b|(?:colou?rs?|cmap)=\"(?!none\")[^\"]*\"")


def fan_map(states: list[Traversability], has_frontiers: bool = True) -> TopoMap:
    """Six visited nodes on a driven chain along y = 0; edges to six frontier nodes at y = 6."""
    n = 6
    positions = [(2.0 * i, 0.0, 0.1 * i) for i in range(n)]
    edges = [(i, i + 1) for i in range(n - 1)]
    kinds = [EdgeKind.DRIVEN.code] * (n - 1)
    codes = [Traversability.TRAVERSABLE.code] * (n - 1)
    if has_frontiers:
        positions += [(2.0 * i, 6.0, 0.0) for i in range(n)]
        for k, (a, f) in enumerate((a, f) for a in range(n) for f in range(n, 2 * n)):
            if states:
                edges.append((a, f))
                kinds.append(EdgeKind.FRONTIER.code)
                codes.append(states[k % len(states)].code)
    count = len(positions)
    return TopoMap(
        positions=np.array(positions),
        orientations=np.tile([0.0, 0.0, 0.0, 1.0], (count, 1)),
        node_kinds=np.array([NodeKind.VISITED.code] * n + [NodeKind.FRONTIER.code] * (count - n),
                            np.int8),
        stamps_ns=np.arange(count, dtype=np.int64),
        edges=np.array(edges, np.int64).reshape(-1, 2),
        edge_kinds=np.array(kinds, np.int8),
        edge_states=np.array(codes, np.int8),
        edge_visibility=np.zeros(len(edges), np.int8),
    )  # fmt: skip


def pixels_near(png: Path, rgb: palette.RGB, tolerance: int = 30) -> int:
    image = cv2.cvtColor(cv2.imread(str(png)), cv2.COLOR_BGR2RGB).astype(int)
    return int((np.abs(image - np.array(rgb)).max(axis=2) <= tolerance).sum())


@pytest.mark.parametrize("state", list(Traversability), ids=lambda s: s.value)
def test_the_map_png_draws_edges_of_each_state_in_the_palette(
    tmp_path: Path, state: Traversability
) -> None:
    # The legend shows every colour once; the fan of edges adds thousands of pixels of its own.
    save_map_picture(fan_map([]), tmp_path / "legend-only.png")
    save_map_picture(fan_map([state]), tmp_path / "fan.png")
    rgb = palette.STATE_RGB[state]
    assert (
        pixels_near(tmp_path / "fan.png", rgb)
        > pixels_near(tmp_path / "legend-only.png", rgb) + 2000
    )


def test_the_map_png_draws_driven_edges_and_frontier_nodes_in_the_palette(tmp_path: Path) -> None:
    save_map_picture(fan_map([], has_frontiers=False), tmp_path / "chain.png")
    chain = fan_map([], has_frontiers=False)
    no_driven = TopoMap(
        chain.positions, chain.orientations, chain.node_kinds, chain.stamps_ns,
        chain.edges[:0], chain.edge_kinds[:0], chain.edge_states[:0], chain.edge_visibility[:0],
    )  # fmt: skip
    save_map_picture(no_driven, tmp_path / "dots.png")
    save_map_picture(fan_map([]), tmp_path / "frontiers.png")
    driven = palette.DRIVEN_RGB
    assert (
        pixels_near(tmp_path / "chain.png", driven)
        > pixels_near(tmp_path / "dots.png", driven) + 200
    )
    frontier = palette.FRONTIER_RGB
    assert (pixels_near(tmp_path / "frontiers.png", frontier)
            > pixels_near(tmp_path / "chain.png", frontier) + 100)  # fmt: skip


def test_the_app_colours_edges_and_frontiers_from_the_palette() -> None:
    assert map_view.FRONTIER_RGB == palette.FRONTIER_RGB
    sources = ["driven", "human traversable", "human untraversable", "unknown",
               "model traversable", "model untraversable"]  # fmt: skip
    expected = [palette.DRIVEN_RGB, palette.STATE_RGB[Traversability.TRAVERSABLE],
                palette.STATE_RGB[Traversability.UNTRAVERSABLE],
                palette.STATE_RGB[Traversability.UNKNOWN],
                palette.PREDICTED_RGB[Traversability.TRAVERSABLE],
                palette.PREDICTED_RGB[Traversability.UNTRAVERSABLE]]  # fmt: skip
    assert [tuple(c) for c in map_view.source_colours(sources)] == expected
    for entry in palette.MAP_LEGEND + palette.LABELING_LEGEND:
        assert f"{entry.label} ({entry.colour})" in map_view.LEGEND_MARKDOWN


def test_the_live_view_colours_edges_and_frontiers_from_the_palette() -> None:
    topo = fan_map(list(Traversability))
    assert (
        live_view.edge_colours(topo) == palette.edge_rgb(topo.edge_kinds, topo.edge_states)
    ).all()
    assert live_view.FRONTIER_RGB == map_view.FRONTIER_RGB == palette.FRONTIER_RGB
    assert {s.code: rgb for s, rgb in palette.STATE_RGB.items()} == live_view.STATE_RGB
    for entry in palette.MAP_LEGEND + palette.RUN_LEGEND:
        assert f"{entry.label} ({entry.colour})" in live_view.LEGEND_MARKDOWN


@pytest.mark.parametrize("module", VIEWS)
def test_no_map_view_spells_out_a_colour_of_its_own(module: str) -> None:
    text = (REPO / module).read_text()
    found = NAMED_COLOUR.findall(text)
    # Shapes such as (0, 2, 3) are no colours; an RGB literal has a channel above 15.
    found += [m.group(0) for m in RGB_TUPLE.finditer(text) if max(map(int, m.groups())) > 15]
    assert not found, f"{module} has colours outside topomap/palette.py: {found}"


def test_with_its_zone_the_map_png_draws_only_the_active_frontier_nodes(tmp_path: Path) -> None:
    # Fan map: frontier nodes at y = 6, x = 0..10 (cell row j = 8 of a 20 m zone of λ = 2 m
    # around the first node (0, 0)), two rows from the driven chain's cells. A visited node at
    # (4.5, 6.5) occupies the cell of the frontier node at (4, 6) and makes its neighbours
    # frontier cells: only the nodes at x = 2 and 6 are active.
    fan = fan_map([])
    topo = TopoMap(
        np.vstack([fan.positions, [[4.5, 6.5, 0.0]]]),
        np.vstack([fan.orientations, [[0.0, 0.0, 0.0, 1.0]]]),
        np.append(fan.node_kinds, np.int8(NodeKind.VISITED.code)),
        np.append(fan.stamps_ns, 99), fan.edges, fan.edge_kinds, fan.edge_states,
        fan.edge_visibility,
    )  # fmt: skip
    zone = FrontierConfig(cell_size_m=2.0, zone_cells=10)
    assert active_frontier_nodes(topo, zone).tolist() == [7, 9]
    save_map_picture(fan_map([], has_frontiers=False), tmp_path / "none.png", frontiers=zone)
    save_map_picture(topo, tmp_path / "all.png")
    save_map_picture(topo, tmp_path / "active.png", frontiers=zone)
    frontier = palette.FRONTIER_RGB
    legend = pixels_near(tmp_path / "none.png", frontier)  # the legend's diamond
    everything = pixels_near(tmp_path / "all.png", frontier) - legend
    active = pixels_near(tmp_path / "active.png", frontier) - legend
    assert everything > 0
    assert active / everything == pytest.approx(2 / 6, abs=0.1)
