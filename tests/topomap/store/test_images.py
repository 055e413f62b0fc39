"""topomap.store.images: looking up a node's camera images."""

from __future__ import annotations

from pathlib import Path

import pytest
from store_factories import site_store

from topomap.errors import StoreError
from topomap.robot_config import RobotConfig


def test_image_lookup_names_what_exists(tmp_path: Path, robot: RobotConfig) -> None:
    store, map_id, _ = site_store(tmp_path, robot)
    assert store.image(map_id, 2, "front").camera == "front"
    with pytest.raises(StoreError, match=r"node 2 has no 'rear' image; it has \["):
        store.image(map_id, 2, "rear")
    store.close()
