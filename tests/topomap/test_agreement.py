from __future__ import annotations

import itertools

import numpy as np
import pytest

from topomap import palette
from topomap.agreement import EdgeAgreement, classify_agreement, count_agreement
from topomap.model import EdgeKind, Traversability

T, U, X = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE, Traversability.UNKNOWN


def test_each_edge_falls_in_one_class() -> None:
    p = np.array([0.9, 0.1, 0.5, np.nan, 0.3, np.nan, 0.7])
    human = {0: T, 1: T, 2: T, 3: U, 5: X, 6: U}
    codes = classify_agreement(human, p, 7)
    assert [list(EdgeAgreement)[c] for c in codes] == [
        EdgeAgreement.AGREE,
        EdgeAgreement.DISAGREE,
        EdgeAgreement.AGREE,  # 0.5 is at the threshold: traversable
        EdgeAgreement.ONLY_HUMAN,
        EdgeAgreement.ONLY_MODEL,
        EdgeAgreement.NEITHER,  # "can't tell" is no verdict
        EdgeAgreement.DISAGREE,
    ]
    assert count_agreement(codes) == {
        EdgeAgreement.AGREE: 2,
        EdgeAgreement.DISAGREE: 2,
        EdgeAgreement.ONLY_MODEL: 1,
        EdgeAgreement.ONLY_HUMAN: 1,
        EdgeAgreement.NEITHER: 1,
    }
    assert (classify_agreement(human, p, 7, threshold=0.95) != codes).sum() == 3


def test_bad_shapes_and_edges_are_refused() -> None:
    with pytest.raises(ValueError, match=r"probabilities has shape \(3,\), expected \(4,\)"):
        classify_agreement({}, np.zeros(3), 4)
    with pytest.raises(ValueError, match=r"label on edge 9; the map has edges 0..3"):
        classify_agreement({9: T}, None, 4)


def test_agreement_colours_keep_driven_edges_blue() -> None:
    kinds = np.array(
        [EdgeKind.DRIVEN.code, EdgeKind.NEIGHBOUR.code, EdgeKind.FRONTIER.code], np.int8
    )
    codes = np.array([EdgeAgreement.DISAGREE.code, EdgeAgreement.DISAGREE.code,
                      EdgeAgreement.ONLY_MODEL.code], np.int8)  # fmt: skip
    assert [tuple(c) for c in palette.agreement_rgb(kinds, codes)] == [
        palette.DRIVEN_RGB,
        palette.AGREEMENT_RGB[EdgeAgreement.DISAGREE],
        palette.AGREEMENT_RGB[EdgeAgreement.ONLY_MODEL],
    ]


def test_the_agreement_legend_names_every_class_in_distinct_colours() -> None:
    legend = {e.rgb for e in palette.AGREEMENT_LEGEND}
    assert set(palette.AGREEMENT_RGB.values()) <= legend
    edges = [e for e in palette.AGREEMENT_LEGEND if e.shape == "edge"]
    for a, b in itertools.combinations(edges, 2):
        gap = np.linalg.norm(np.array(a.rgb, float) - np.array(b.rgb, float))
        assert gap > 80, f"{a.label} and {b.label} look alike"
    markdown = palette.legend_markdown(palette.AGREEMENT_LEGEND)
    for entry in palette.AGREEMENT_LEGEND:
        assert f"{entry.label} ({entry.colour})" in markdown
