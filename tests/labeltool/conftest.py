from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from served_app import LabelTool, free_port
from site_factory import write_site

from labeltool.app import AppConfig, LabelApp
from topomap.store.store import Store


@pytest.fixture
def site_db(tmp_path: Path) -> tuple[Path, int]:
    db = tmp_path / "site.sqlite"
    return db, write_site(db)


def _start(db: Path, map_id: int, **config: object) -> Iterator[LabelTool]:
    store = Store.open(db, create=False)
    app = LabelApp(store, AppConfig(port=free_port(), **config))  # type: ignore[arg-type]
    try:
        yield LabelTool(app, store, map_id, db)
    finally:
        app.stop()
        store.close()


@pytest.fixture
def labeltool(site_db: tuple[Path, int]) -> Iterator[LabelTool]:
    yield from _start(*site_db, annotator="alice")


@pytest.fixture
def labeltool_with_token(site_db: tuple[Path, int]) -> Iterator[LabelTool]:
    yield from _start(*site_db, annotator="alice", token="s3cret-token")


@pytest.fixture
def page(browser: object) -> Iterator[object]:
    context = browser.new_context(viewport={"width": 1920, "height": 1080})  # type: ignore[attr-defined]
    page = context.new_page()
    yield page
    context.close()
