"""The disagreement queue on a hand-made store, and what the edge panel says about each edge."""

from __future__ import annotations

from pathlib import Path

import pytest
from review_factory import MODEL, ReviewedSite, write_reviewed_site

from labeltool.evidence import NO_MODEL_HINT, disagreement_reason, read_evidence
from labeltool.session import ClientSession, Labeler, LeaseBook, MapContext
from topomap.model import Traversability
from topomap.queue import QueueKind
from topomap.store.store import Store

T, U, X = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE, Traversability.UNKNOWN


@pytest.fixture
def reviewed(tmp_path: Path) -> ReviewedSite:
    return write_reviewed_site(tmp_path / "reviewed.sqlite")


def _context(store: Store, site: ReviewedSite) -> MapContext:
    built = store.load_built(site.map_id)
    assert built is not None
    return MapContext(store.get_map("forest-a"), built.topo)


def test_disagreement_queue_puts_annotators_first_then_model_by_confidence(
    reviewed: ReviewedSite,
) -> None:
    e = reviewed.edges
    with Store.open(reviewed.db) as store:
        context = _context(store, reviewed)
        labeler = Labeler(store, LeaseBook(labelled=store.labelled_among))
        with_model = ClientSession(1, "carol", context, QueueKind.DISAGREEMENT, MODEL)
        # e0: alice and bob differ; e1 (0.95) and e2 (0.60): people say untraversable, the model
        # traversable, most confident first; e4's only label is the oracle's, which is no one.
        assert labeler.candidates(with_model).tolist() == [e[0], e[1], e[2]]
        without_model = ClientSession(2, "dave", context, QueueKind.DISAGREEMENT)
        assert labeler.candidates(without_model).tolist() == [e[0]]
        assert labeler.next_edge(with_model) == e[0]
        # carol's review of e0 leaves it disputed (alice T; bob, carol U), but not for her
        result = labeler.submit(with_model, U)
        assert result is not None and result[1] == e[1]
        assert with_model.remaining == 2  # e1, e2
        assert labeler.next_edge(without_model) == e[0]


def test_review_panel_says_who_disagrees_with_whom(reviewed: ReviewedSite) -> None:
    e = reviewed.edges
    with Store.open(reviewed.db) as store:
        context = _context(store, reviewed)
        first = read_evidence(store, context, e[0], MODEL, is_review=True)
        second = read_evidence(store, context, e[1], MODEL, is_review=True)
        agreed = read_evidence(store, context, e[3], MODEL, is_review=True)
    assert first.labels == (("alice", T), ("bob", U), ("oracle", U))
    assert first.labels_markdown() == (
        "**Labels**: alice: traversable · bob: untraversable · "
        "oracle (simulator ground truth): untraversable  \n"
        "**Why in review**: annotators disagree: alice says traversable, bob says untraversable."
    )
    assert second.labels_markdown().endswith(
        "people and model disagree: alice, bob say untraversable, "
        "model trav-test says traversable (0.95)."
    )
    assert agreed.labels_markdown().endswith(
        "alice says traversable, and model trav-test agrees (0.90)."
    )


def test_panel_shows_edge_and_per_image_probabilities(reviewed: ReviewedSite) -> None:
    e = reviewed.edges
    a, b = reviewed.ends
    with Store.open(reviewed.db) as store:
        context = _context(store, reviewed)
        evidence = read_evidence(store, context, e[0], MODEL)
        unpredicted = read_evidence(store, context, e[6], MODEL)
        no_model = read_evidence(store, context, e[0], None)
    assert evidence.edge_probability == pytest.approx(0.83)
    assert evidence.model_markdown().startswith("**Model trav-test**: edge 0.83, traversable")
    assert [(v.camera, v.probability) for v in evidence.images_a] == [
        ("left", 0.83),
        ("front", 0.41),
        ("right", None),
    ]
    assert evidence.images_markdown("A") == (
        f"Model on node A ({a}) toward node B ({b}): left 0.83 · front 0.41 · right –"
    )
    assert evidence.images_markdown("B") == (
        f"Model on node B ({b}) toward node A ({a}): left – · front – · right 0.12"
    )
    # outside review a person labelling sees the people's labels but not the ground truth
    assert evidence.labels == (("alice", T), ("bob", U))
    assert "Why in review" not in evidence.labels_markdown()
    assert unpredicted.model_markdown() == f"**Model trav-test**: no prediction for edge {e[6]}."
    assert no_model.model_markdown() == NO_MODEL_HINT
    assert no_model.images_markdown("A") == ""


def test_disagreement_reason_abstains_on_cant_tell_and_needs_a_model_to_compare() -> None:
    assert disagreement_reason({"alice": X, "bob": T}, 0.1, "m") == (
        "people and model disagree: bob says traversable, model m says untraversable (0.10)."
    )
    assert disagreement_reason({"alice": U}, None, None) == (
        "alice says untraversable; no model prediction to compare with."
    )
    assert disagreement_reason({"alice": X}, 0.9, "m") == (
        "no person has judged this edge (opened from the map)."
    )
