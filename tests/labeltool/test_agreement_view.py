"""The map's agreement colours on a hand-made store: people's majority against the model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from review_factory import MODEL, write_reviewed_site

from labeltool.panels.map_view import agreement_colours
from labeltool.review import human_majority
from topomap import palette
from topomap.agreement import EdgeAgreement
from topomap.model import EdgeKind
from topomap.queue import probability_array
from topomap.store.store import Store


def test_agreement_colours_on_a_hand_made_store(tmp_path: Path) -> None:
    site = write_reviewed_site(tmp_path / "reviewed.sqlite")
    e = site.edges
    with Store.open(site.db) as store:
        topo = store.load_map(site.map_id)
        human = human_majority(store.labels(site.map_id))
        p = probability_array(store.edge_predictions(site.map_id, MODEL), topo.num_edges)
    colours, counts = agreement_colours(topo, human, p)
    expected = {
        e[0]: EdgeAgreement.DISAGREE,  # alice T, bob U: a tie is untraversable; model 0.83
        e[1]: EdgeAgreement.DISAGREE,
        e[2]: EdgeAgreement.DISAGREE,
        e[3]: EdgeAgreement.AGREE,
        e[4]: EdgeAgreement.ONLY_MODEL,  # the oracle's label is no person's
        e[5]: EdgeAgreement.AGREE,  # alice's latest label counts
        e[6]: EdgeAgreement.ONLY_HUMAN,
    }
    for edge, agreement in expected.items():
        assert tuple(colours[edge]) == palette.AGREEMENT_RGB[agreement], (edge, agreement)
    driven = topo.edge_kinds == EdgeKind.DRIVEN.code
    assert (colours[driven] == palette.DRIVEN_RGB).all()
    others = ~driven
    others[list(expected)] = False
    assert (colours[others] == palette.AGREEMENT_RGB[EdgeAgreement.NEITHER]).all()
    assert counts == {
        EdgeAgreement.AGREE: 2,
        EdgeAgreement.DISAGREE: 3,
        EdgeAgreement.ONLY_MODEL: 1,
        EdgeAgreement.ONLY_HUMAN: 1,
        EdgeAgreement.NEITHER: int(others.sum()),
    }


def test_without_a_model_every_judged_edge_is_only_human(tmp_path: Path) -> None:
    site = write_reviewed_site(tmp_path / "reviewed.sqlite")
    with Store.open(site.db) as store:
        topo = store.load_map(site.map_id)
        human = human_majority(store.labels(site.map_id))
    colours, counts = agreement_colours(topo, human, None)
    assert counts[EdgeAgreement.ONLY_HUMAN] == 6  # e0..e3, e5, e6
    assert counts[EdgeAgreement.AGREE] == counts[EdgeAgreement.ONLY_MODEL] == 0
    assert tuple(colours[site.edges[0]]) == palette.AGREEMENT_RGB[EdgeAgreement.ONLY_HUMAN]
    assert np.isin(colours[site.edges[4]], palette.AGREEMENT_RGB[EdgeAgreement.NEITHER]).all()
