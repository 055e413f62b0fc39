from __future__ import annotations

import itertools

import numpy as np
import pytest

from topomap import palette
from topomap.model import EdgeKind, Traversability


def contrast_on_white(rgb: palette.RGB) -> float:
    """WCAG contrast ratio of ``rgb`` against white (1 = invisible, 21 = black)."""
    linear = [(c / 255) / 12.92 if c <= 10 else ((c / 255 + 0.055) / 1.055) ** 2.4 for c in rgb]
    luminance = 0.2126 * linear[0] + 0.7152 * linear[1] + 0.0722 * linear[2]
    return 1.05 / (luminance + 0.05)


def test_driven_edges_take_the_driven_colour_whatever_their_state() -> None:
    kinds = np.array([EdgeKind.DRIVEN.code, EdgeKind.NEIGHBOUR.code, EdgeKind.FRONTIER.code,
                      EdgeKind.NEIGHBOUR.code, EdgeKind.DRIVEN.code], np.int8)  # fmt: skip
    states = np.array([Traversability.TRAVERSABLE.code, Traversability.TRAVERSABLE.code,
                       Traversability.UNTRAVERSABLE.code, Traversability.UNKNOWN.code,
                       Traversability.UNTRAVERSABLE.code], np.int8)  # fmt: skip
    colours = palette.edge_rgb(kinds, states)
    assert colours.shape == (5, 3) and colours.dtype == np.uint8
    assert [tuple(c) for c in colours] == [
        palette.DRIVEN_RGB,
        palette.STATE_RGB[Traversability.TRAVERSABLE],
        palette.STATE_RGB[Traversability.UNTRAVERSABLE],
        palette.STATE_RGB[Traversability.UNKNOWN],
        palette.DRIVEN_RGB,
    ]
    assert palette.edge_rgb(kinds[:0], states[:0]).shape == (0, 3)


@pytest.mark.parametrize("entry", palette.MAP_LEGEND + palette.RUN_LEGEND, ids=lambda e: e.label)
def test_map_colours_read_on_a_white_background(entry: palette.LegendEntry) -> None:
    assert contrast_on_white(entry.rgb) >= 2.5, f"{entry.label} {entry.rgb} is too pale on white"


def test_the_map_legend_colours_are_distinct_from_each_other_and_from_the_heights() -> None:
    colours = {e.label: np.array(e.rgb, float) for e in palette.MAP_LEGEND}
    for (a, ca), (b, cb) in itertools.combinations(colours.items(), 2):
        assert np.linalg.norm(ca - cb) > 80, f"{a} and {b} look alike"
    heights = palette.height_rgb(np.linspace(0.0, 1.0, 64)).astype(float)  # (64, 3)
    nearest = np.linalg.norm(heights - colours["frontier node"], axis=1).min()
    assert nearest > 120, "frontier nodes must stand out from every height colour"


def test_height_colours_span_the_colour_map_and_a_flat_map_is_mid_range() -> None:
    z = np.array([-1.0, 0.0, 3.0])
    colours = palette.height_rgb(z)
    assert colours.shape == (3, 3) and colours.dtype == np.uint8
    flat = palette.height_rgb(np.zeros(4))
    assert (flat == flat[0]).all() and not (flat[0] == colours[0]).all()


def test_the_legend_names_every_entry_with_its_colour() -> None:
    text = palette.legend_text()
    for entry in palette.MAP_LEGEND:
        assert f"{entry.label} {entry.colour}" in text
    assert text.endswith(palette.HEIGHT_NOTE)
    markdown = palette.legend_markdown(palette.MAP_LEGEND + palette.LABELING_LEGEND)
    for entry in palette.MAP_LEGEND + palette.LABELING_LEGEND:
        assert f'color:{palette.hex_colour(entry.rgb)}">' in markdown
        assert f"{entry.label} ({entry.colour})" in markdown


def test_hex_colour_round_trips() -> None:
    assert palette.hex_colour((31, 119, 180)) == "#1f77b4"
    assert palette.hex_colour((0, 0, 0)) == "#000000"
