"""The labeling app in real headless Chromium: label, undo, two annotators, kill -9, token."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import cv2
import numpy as np
from playwright.sync_api import Browser, Locator, Page, expect
from served_app import LabelTool, free_port

from labeltool.render import NODE_B_RGB
from topomap import palette
from topomap.model import Traversability
from topomap.store.store import Store

TIMEOUT_MS = 20_000
EDGE_TITLE = re.compile(r"Edge (\d+)")
PANORAMAS = "img[src^='blob:']"
"""viser's GUI images (the panoramas); its logo is an inline SVG."""


def current_edge(page: Page) -> int:
    title = page.get_by_text(EDGE_TITLE).first
    expect(title).to_be_visible(timeout=TIMEOUT_MS)
    match = EDGE_TITLE.search(title.inner_text())
    assert match is not None
    return int(match.group(1))


def wait_labelled(page: Page, count: int) -> None:
    expect(page.get_by_text(f"· {count} by you")).to_be_visible(timeout=TIMEOUT_MS)


def comment_box(page: Page) -> Locator:
    """The comment input (viser's labels point at ids its inputs do not carry)."""
    return page.get_by_text("Comment", exact=True).locator(
        "xpath=ancestor::div[contains(@class,'mantine-Flex-root')][1]//input"
    )


def has_marker_colour(png: bytes) -> bool:
    bgr = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    rgb = bgr[..., ::-1].astype(int)
    close = np.abs(rgb - np.array(NODE_B_RGB)).sum(axis=2) < 60
    return int(close.sum()) > 20


def test_label_twenty_edges_with_hotkeys_and_buttons_then_undo(
    labeltool: LabelTool, page: Page
) -> None:
    page.goto(labeltool.url)
    expect(page.get_by_role("button", name="Traversable", exact=True)).to_be_visible(
        timeout=TIMEOUT_MS
    )
    image_a = page.locator(PANORAMAS).first
    expect(image_a).to_be_visible(timeout=TIMEOUT_MS)
    box = image_a.bounding_box()
    assert box is not None and box["width"] >= 900
    actions = [
        ("button", "Traversable", Traversability.TRAVERSABLE),
        ("key", "r", Traversability.UNTRAVERSABLE),
        ("button", "Untraversable", Traversability.UNTRAVERSABLE),
        ("key", "t", Traversability.TRAVERSABLE),
        ("button", "Can't tell", Traversability.UNKNOWN),
        ("key", "c", Traversability.UNKNOWN),
    ]
    expected: list[tuple[int, Traversability, str]] = []
    saw_marker = False
    for k in range(20):
        edge = current_edge(page)
        if not saw_marker:
            saw_marker = has_marker_colour(image_a.screenshot())
        how, name, state = actions[k % len(actions)]
        comment = ""
        if k == 2:  # typing letters that are hotkeys into the comment labels nothing
            comment = "rocky tree trunk"
            comment_box(page).press_sequentially(comment)
        if how == "button":
            page.get_by_role("button", name=name, exact=True).click()
        else:
            page.locator("body").press(name)
        wait_labelled(page, k + 1)
        expected.append((edge, state, comment))
    assert saw_marker, "no panorama showed the other node's yellow marker"
    page.get_by_role("button", name="Undo", exact=True).click()
    wait_labelled(page, 19)
    assert current_edge(page) == expected[-1][0]
    stored = labeltool.store.labels(labeltool.map_id)
    assert [(s.edge_index, s.state, s.comment) for s in stored] == expected[:19]
    assert {s.annotator for s in stored} == {"alice"}
    everything = labeltool.store.labels(labeltool.map_id, include_retracted=True)
    assert [(s.edge_index, s.state, s.comment) for s in everything] == expected


def test_two_browsers_label_at_once_and_never_share_an_edge(
    labeltool: LabelTool, browser: Browser
) -> None:
    contexts = [browser.new_context(viewport={"width": 1920, "height": 1080}) for _ in range(2)]
    try:
        pages = [c.new_page() for c in contexts]
        for page in pages:
            page.goto(labeltool.url)
            expect(page.get_by_role("button", name="Skip", exact=True)).to_be_visible(
                timeout=TIMEOUT_MS
            )
        annotator = pages[1].locator(
            "input[value='alice']"
        )  # viser's labels miss their inputs' ids
        annotator.fill("bob")
        expect(pages[1].get_by_text("Labeling as bob.")).to_be_visible(timeout=TIMEOUT_MS)
        shown: list[tuple[int, int]] = []
        for k in range(6):
            edges = (current_edge(pages[0]), current_edge(pages[1]))
            assert edges[0] != edges[1]
            shown.append(edges)
            for page in pages:
                page.get_by_role("button", name="Traversable", exact=True).click()
            for page in pages:
                wait_labelled(page, k + 1)
        stored = labeltool.store.labels(labeltool.map_id)
        by = {
            name: [s.edge_index for s in stored if s.annotator == name] for name in ("alice", "bob")
        }
        assert len(by["alice"]) == len(by["bob"]) == 6
        assert not set(by["alice"]) & set(by["bob"])
    finally:
        for context in contexts:
            context.close()


def _wait_http(url: str, deadline_s: float) -> None:
    end = time.monotonic() + deadline_s
    while True:
        try:
            with urllib.request.urlopen(url, timeout=1.0):
                return
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.1)  # polling a subprocess's port, not a test wait on the UI


def test_kill_9_during_labeling_loses_no_acknowledged_label(
    site_db: tuple[Path, int], page: Page
) -> None:
    db, map_id = site_db
    port = free_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "labeltool.cli", "--db", str(db), "--port", str(port),
         "--annotator", "carol"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )  # fmt: skip
    try:
        _wait_http(f"http://127.0.0.1:{port}", 60.0)
        page.goto(f"http://127.0.0.1:{port}")
        acknowledged = []
        for k in range(5):
            edge = current_edge(page)
            page.get_by_role("button", name="Untraversable", exact=True).click()
            wait_labelled(page, k + 1)
            acknowledged.append(edge)
        page.get_by_role("button", name="Traversable", exact=True).click()
    finally:
        os.kill(server.pid, signal.SIGKILL)
        server.wait(timeout=30)
    assert server.returncode == -signal.SIGKILL
    with Store.open(db, create=False) as store:
        stored = store.labels(map_id)
    edges = [s.edge_index for s in stored]
    assert edges[:5] == acknowledged
    assert len(edges) in (5, 6)  # the unacknowledged sixth may or may not have landed


def test_wrong_token_sees_no_images(labeltool_with_token: LabelTool, page: Page) -> None:
    page.goto(labeltool_with_token.url)
    page.get_by_role("dialog").get_by_role("textbox").fill("not-the-token")
    page.get_by_role("button", name="Enter token").click()
    expect(page.get_by_text("Wrong token.")).to_be_visible(timeout=TIMEOUT_MS)
    expect(page.locator(PANORAMAS)).to_have_count(0)
    expect(page.get_by_role("button", name="Traversable", exact=True)).to_have_count(0)
    expect(page.get_by_text("forest-a")).to_have_count(0)
    page.get_by_role("dialog").get_by_role("textbox").fill("s3cret-token")
    page.get_by_role("button", name="Enter token").click()
    expect(page.locator(PANORAMAS).first).to_be_visible(timeout=TIMEOUT_MS)


def test_map_legend_shows_the_palette(labeltool: LabelTool, page: Page) -> None:
    page.goto(labeltool.url)
    current_edge(page)
    page.get_by_text("Map legend").click()
    legend = page.get_by_text("driven edge (blue)")
    expect(legend).to_be_visible(timeout=TIMEOUT_MS)
    entries = palette.MAP_LEGEND + palette.LABELING_LEGEND
    for entry in entries:
        expect(legend).to_contain_text(f"{entry.label} ({entry.colour})")
    swatches = legend.locator("span").evaluate_all("s => s.map(e => getComputedStyle(e).color)")
    assert swatches == [f"rgb({r}, {g}, {b})" for r, g, b in (e.rgb for e in entries)]
