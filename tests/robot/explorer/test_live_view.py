"""The live view in real headless Chromium: the scene of a run, updated as the store grows."""

from __future__ import annotations

import json
import logging
import re
import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import TracebackType
from typing import Self

import cv2
import numpy as np
import pytest
from explore_factories import small_robot, small_site
from playwright.sync_api import Browser, Page, expect

from robot.backends.base import Observation
from robot.backends.oracle import OracleController, OracleEdgeScorer
from robot.backends.recording import RecordingBackend, RobotState
from robot.backends.sim import SimBackend
from robot.explore_cli import explore
from robot.explorer import Explorer, ExplorerConfig, PlanSnapshot, RunResult
from robot.live_view import (
    FRONTIER_RGB,
    STATE_RGB,
    LiveView,
    LiveViewConfig,
    describe_map,
    edge_colours,
)
from topomap.errors import ConfigError
from topomap.model import EdgeKind
from topomap.robot_config import RobotConfig
from topomap.store import Store

TIMEOUT_MS = 30_000
MAP = "live-run"
NODES_TEXT = re.compile(r"^(\d+) nodes · \d+ edges")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(condition: Callable[[], bool], what: str, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


class PacedBackend:
    """A RobotBackend that lets the test release the run tick by tick (commands wait)."""

    def __init__(self, inner: RecordingBackend) -> None:
        self.inner = inner
        self.ticks = 0
        self._allowed = 0
        self._is_free = False
        self._changed = threading.Condition()

    @property
    def camera_names(self) -> tuple[str, ...]:
        return self.inner.camera_names

    def release(self, ticks: int) -> None:
        with self._changed:
            self._allowed += ticks
            self._changed.notify_all()

    def run_free(self) -> None:
        with self._changed:
            self._is_free = True
            self._changed.notify_all()

    def is_paused(self) -> bool:
        with self._changed:
            return not self._is_free and self.ticks >= self._allowed

    def observe(self, with_images: bool = False) -> Observation:
        return self.inner.observe(with_images)

    def command(self, v_mps: float, omega_radps: float) -> None:
        with self._changed:
            self._changed.wait_for(lambda: self._is_free or self.ticks < self._allowed, 60.0)
            self.ticks += 1
        self.inner.command(v_mps, omega_radps)

    def close(self) -> None:
        self.inner.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


@pytest.fixture
def page(browser: Browser) -> Iterator[Page]:
    context = browser.new_context(viewport={"width": 1280, "height": 800})
    page = context.new_page()
    yield page
    context.close()


def rendered_pixels(page: Page, rgb: tuple[int, int, int]) -> int:
    """Pixels near colour ``rgb`` in the middle of the 3D canvas, where the view frames the zone.

    The middle half leaves out the panel (top right) and viser's notices (top left; the one
    about software WebGL has an orange bar).
    """
    png = page.locator("canvas").first.screenshot()
    bgr = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert bgr is not None
    h, w = bgr.shape[:2]
    middle = bgr[h // 4 : 3 * h // 4, w // 4 : 3 * w // 4, ::-1].astype(int)
    distance = np.abs(middle - np.array(rgb)).sum(axis=2)
    return int((distance < 60).sum())


def _visited(db: Path) -> int:
    with Store.open(db, create=False) as store:
        built = store.load_built(store.get_map(MAP).id)
    return 0 if built is None else int(built.topo.visited_mask.sum())


def _shown_nodes(page: Page) -> int:
    text = page.get_by_text(NODES_TEXT).first
    expect(text).to_be_visible(timeout=TIMEOUT_MS)
    match = NODES_TEXT.search(text.inner_text())
    assert match is not None
    return int(match.group(1))


class PacedRun:
    """An explorer run over the small site in its own thread, released tick by tick.

    MuJoCo's EGL context belongs to the thread that makes it, so the simulator is built in the
    run's thread; the test thread drives the browser.
    """

    def __init__(self, robot: RobotConfig, db: Path, mcap: Path) -> None:
        self.robot, self.db, self.mcap = robot, db, mcap
        self.paced: PacedBackend | None = None
        self.explorer: Explorer | None = None
        self.result: RunResult | None = None
        self.error: BaseException | None = None
        self.ready = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        try:
            site = small_site()
            with (
                SimBackend(site, self.robot, seed=0) as sim,
                RecordingBackend(sim, self.robot, self.mcap) as recorder,
                PacedBackend(recorder) as paced,
                Store.open(self.db, create=True) as store,
            ):
                cameras = tuple(c.model() for c in self.robot.cameras)
                explorer = Explorer(
                    paced, store, self.robot,
                    OracleEdgeScorer(site, sim.truth, cameras, site.origin),
                    OracleController(site, sim.truth, site.origin),
                    site=site.name, map_name=MAP, origin=site.origin,
                    config=ExplorerConfig(max_duration_s=40.0),
                )  # fmt: skip
                self.paced, self.explorer = paced, explorer
                self.ready.set()
                self.result = explorer.run()
        except BaseException as err:
            self.error = err
            self.ready.set()
            raise

    def state(self) -> RobotState | None:
        return self.paced.inner.latest_state() if self.paced is not None else None

    def plan(self) -> PlanSnapshot | None:
        return self.explorer.current_plan() if self.explorer is not None else None

    def step(self, ticks: int) -> int:
        """Release ``ticks`` control ticks, wait until they ran; the nodes stored then."""
        assert self.paced is not None
        self.paced.release(ticks)
        paced = self.paced
        wait_for(lambda: paced.is_paused() or self.error is not None, f"{ticks} ticks")
        assert self.error is None
        return _visited(self.db)

    def finish(self) -> RunResult:
        if self.paced is not None:
            self.paced.run_free()
        self.thread.join(timeout=120.0)
        assert self.error is None and self.result is not None
        return self.result


def test_live_view_shows_the_run_and_its_node_count_follows_the_store(
    tmp_path: Path, sim_robot: RobotConfig, page: Page
) -> None:
    db = tmp_path / "live.sqlite"
    config = LiveViewConfig(port=free_port(), refresh_s=0.2)
    run = PacedRun(small_robot(sim_robot), db, tmp_path / "live.mcap")
    try:
        assert run.ready.wait(60.0) and run.error is None
        with LiveView(
            db, MAP, config=config, model="oracle-trav", robot_state=run.state, plan=run.plan
        ) as view:
            first = run.step(10)
            assert first >= 1
            page.goto(view.url)
            expect(page.locator("canvas").first).to_be_visible(timeout=TIMEOUT_MS)
            expect(page.get_by_text(f"Live map {MAP}")).to_be_visible(timeout=TIMEOUT_MS)
            expect(page.get_by_text(f"{first} nodes ·")).to_be_visible(timeout=TIMEOUT_MS)
            expect(page.get_by_text(re.compile(r"Robot at \(-?\d"))).to_be_visible(
                timeout=TIMEOUT_MS
            )
            # The scene draws the map: frontier diamonds in the report's orange.
            wait_for(lambda: rendered_pixels(page, FRONTIER_RGB) > 50, "frontiers drawn", 30.0)
            later = run.step(60)
            assert later > first
            expect(page.get_by_text(f"{later} nodes ·")).to_be_visible(timeout=TIMEOUT_MS)
            assert _shown_nodes(page) == later
            # The panel shows the explorer's own plan (paused between ticks: it stays put).
            plan = run.plan()
            assert plan is not None and plan.frontier is not None
            shown = f"Plan: frontier node {plan.frontier} over {len(plan.path_nodes) - 1} edges"
            expect(page.get_by_text(shown)).to_be_visible(timeout=TIMEOUT_MS)
            expect(page.get_by_text(f"waypoint node {plan.waypoint}")).to_be_visible(
                timeout=TIMEOUT_MS
            )
    finally:
        result = run.finish()
    assert result.nodes >= later


@pytest.mark.slow
def test_edge_colours_and_summary_follow_states(tmp_path: Path, sim_robot: RobotConfig) -> None:
    from explore_factories import explore_small

    result, _ = explore_small(sim_robot, tmp_path / "s.sqlite", max_duration_s=30.0)
    with Store.open(tmp_path / "s.sqlite", create=False) as store:
        topo = store.load_map(result.map_id, model="oracle-trav")
    colours = edge_colours(topo)
    assert colours.shape == (topo.num_edges, 3)
    driven = topo.edge_kinds == EdgeKind.DRIVEN.code
    assert driven.any() and (colours[driven] == (0x1F, 0x77, 0xB4)).all()
    for e in np.flatnonzero(~driven):
        assert tuple(colours[e]) == STATE_RGB[int(topo.edge_states[e])]
    text = describe_map(topo)
    assert text.startswith(f"{int(topo.visited_mask.sum())} nodes · {topo.num_edges} edges (")
    assert text.endswith(f"· {int(topo.frontier_mask.sum())} frontier nodes")


def test_live_view_config_rejects_bad_values() -> None:
    with pytest.raises(ConfigError, match=r"port=70000"):
        LiveViewConfig(port=70000)
    with pytest.raises(ConfigError, match=r"refresh_s=0"):
        LiveViewConfig(refresh_s=0)
    with pytest.raises(ConfigError, match=r"threshold=1.5"):
        LiveViewConfig(threshold=1.5)


@pytest.mark.slow
def test_explore_live_starts_the_view_for_the_run_and_stops_it_after(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="robot.live_view")
    port = free_port()
    out = tmp_path / "run"
    explore(
        db=str(tmp_path / "x.sqlite"), out=out, sim=5, size="10x10", max_minutes=0.2,
        live=True, port=port, mcap=False, oracle=True,
    )  # fmt: skip
    settings = json.loads((out / "config.json").read_text())
    assert settings["live"]["port"] == port and settings["record"] is None
    assert f"live view of map 'explore-sim-5-10x10-kinematic' at http://127.0.0.1:{port}" in (
        caplog.text
    )
    with socket.socket() as s:  # the view's server is gone with the run: the port is free
        s.bind(("127.0.0.1", port))
