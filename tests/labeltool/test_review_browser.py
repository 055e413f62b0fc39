"""The review panel in real headless Chromium: a model chosen, the disagreement queue."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright.sync_api import Page, expect
from review_factory import MODEL, ReviewedSite, write_reviewed_site
from served_app import LabelTool, free_port

from labeltool.app import AppConfig, LabelApp
from topomap.queue import QueueKind
from topomap.store.store import Store

pytestmark = pytest.mark.slow

TIMEOUT_MS = 20_000
EDGE_TITLE = re.compile(r"Edge (\d+)")


@pytest.fixture
def reviewed(tmp_path: Path) -> ReviewedSite:
    return write_reviewed_site(tmp_path / "reviewed.sqlite")


@pytest.fixture
def review_tool(reviewed: ReviewedSite) -> Iterator[LabelTool]:
    store = Store.open(reviewed.db, create=False)
    config = AppConfig(
        port=free_port(), annotator="carol", queue=QueueKind.DISAGREEMENT, model=MODEL
    )
    app = LabelApp(store, config)
    try:
        yield LabelTool(app, store, reviewed.map_id, reviewed.db)
    finally:
        app.stop()
        store.close()


def shown_edge(page: Page) -> int:
    title = page.get_by_text(EDGE_TITLE).first
    expect(title).to_be_visible(timeout=TIMEOUT_MS)
    match = EDGE_TITLE.search(title.inner_text())
    assert match is not None
    return int(match.group(1))


def expect_text(page: Page, text: str) -> None:
    expect(page.get_by_text(text).first).to_be_visible(timeout=TIMEOUT_MS)


def test_review_panel_shows_model_images_and_annotators(
    review_tool: LabelTool, reviewed: ReviewedSite, page: Page
) -> None:
    e = reviewed.edges
    a, b = reviewed.ends
    page.goto(review_tool.url)
    assert shown_edge(page) == e[0]
    expect_text(page, "Model trav-test: edge 0.83, traversable")
    expect_text(
        page, f"Model on node A ({a}) toward node B ({b}): left 0.83 · front 0.41 · right –"
    )
    expect_text(page, f"Model on node B ({b}) toward node A ({a}): left – · front – · right 0.12")
    expect_text(
        page,
        "alice: traversable · bob: untraversable · oracle (simulator ground truth): untraversable",
    )
    expect_text(page, "annotators disagree: alice says traversable, bob says untraversable.")
    expect_text(page, "· 9 labelled today")  # people's labels; the oracle's two are no one's

    page.get_by_role("button", name="Untraversable", exact=True).click()
    expect_text(page, "model trav-test says traversable (0.95)")
    assert shown_edge(page) == e[1]
    labels = review_tool.store.labels(reviewed.map_id)
    assert [(s.edge_index, s.annotator) for s in labels][-1] == (e[0], "carol")

    page.get_by_role("tab", name="Confusion by site").click()
    page.get_by_role("button", name="Refresh confusion").click()
    expect_text(page, "balanced acc.")
    expect_text(page, "75.0%")  # FP rate of site-a: 3 of 4 untraversable edges called traversable


def test_map_colours_by_agreement(review_tool: LabelTool, page: Page) -> None:
    page.goto(review_tool.url)
    shown_edge(page)
    page.get_by_text("Map legend").click()
    expect_text(page, "driven edge (blue)")
    page.get_by_role("combobox", name="Edge colours").click()
    page.get_by_role("option", name="agreement").click()
    expect_text(page, "people and model disagree (vermillion)")
    expect_text(page, "agree 2 · disagree 3 · only model 1 · only human 1")
