"""topomap.store.stats: what a store holds, as text and JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from store_factories import site_db

from topomap.cli import main
from topomap.robot_config import RobotConfig


def test_stats_json_on_stdout(
    tmp_path: Path, robot: RobotConfig, capsys: pytest.CaptureFixture[str]
) -> None:
    db = site_db(tmp_path, robot)
    assert main(["stats", "--db", str(db), "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert stats["site-a"]["nodes"] == 12
    assert stats["site-a"]["edges"]["driven"] == {"traversable": 11}
    assert main(["stats", "--db", str(db)]) == 0
    text = capsys.readouterr().out
    assert "map 'site-a' (site 'gault'): 1 recordings" in text
    assert "driven edges: 11 (traversable 11)" in text
