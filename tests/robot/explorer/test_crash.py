from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from topomap.model import NodeKind
from topomap.store import Store

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[2]

_CHILD = """
import sys
from pathlib import Path
from explore_factories import explore_small
from topomap.robot_config import load_robot_config
robot = load_robot_config(Path(sys.argv[1]))
explore_small(robot, Path(sys.argv[2]), name="crash-run")
"""


def _visited_nodes(db: Path) -> int:
    if not db.exists():
        return 0
    with Store.open(db) as store:
        maps = store.list_maps()
        if not maps:
            return 0
        built = store.load_built(maps[0].id)
    return 0 if built is None else int(built.topo.visited_mask.sum())


def _wait_for_nodes(child: subprocess.Popen[bytes], db: Path, count: int) -> None:
    """Until the running explorer ``child`` has stored ``count`` visited nodes in ``db``."""
    deadline = time.monotonic() + 300.0
    while _visited_nodes(db) < count:
        assert child.poll() is None, child.stderr.read().decode() if child.stderr else ""
        assert time.monotonic() < deadline, f"the explorer stored no {count} nodes in 300 s"
        time.sleep(0.2)


@pytest.mark.slow
def test_killed_mid_run_the_store_keeps_a_consistent_map(tmp_path: Path) -> None:
    db = tmp_path / "crash.sqlite"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(HERE), str(REPO)]))
    env.setdefault("MUJOCO_GL", "egl")
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(REPO / "data/robots/sim-husky.yaml"), str(db)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        _wait_for_nodes(child, db, 8)
        child.send_signal(signal.SIGKILL)
    finally:
        child.kill()
        child.wait()
    assert child.returncode == -signal.SIGKILL
    with Store.open(db) as store:
        info = store.get_map("crash-run")
        built = store.load_built(info.id)
        assert built is not None
        topo = built.topo
        visited = np.flatnonzero(topo.node_kinds == NodeKind.VISITED.code)
        assert len(visited) >= 8
        # Every stored node has its three images, every edge and visibility row refers to
        # stored nodes: nothing half-written survived the kill.
        for node in visited:
            assert len(store.node_images(info.id, int(node))) == 3
        assert topo.edges.max() < topo.num_nodes
        assert built.visibility.viewer.max() < topo.num_nodes
        predictions = store.edge_predictions(info.id, "oracle-trav")
        assert predictions
        assert max(predictions) < topo.num_edges
        # The map can be reloaded with states resolved and planned on again.
        resolved = store.load_map(info.id, model="oracle-trav")
    assert resolved.num_nodes == topo.num_nodes


@pytest.mark.slow
def test_sigterm_ends_the_run_with_its_report_and_a_consistent_map(tmp_path: Path) -> None:
    db, out = tmp_path / "term.sqlite", tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    env.setdefault("MUJOCO_GL", "egl")
    command = [sys.executable, "-m", "topomap.cli", "explore", "--sim", "5", "--oracle"]
    command += ["--max-minutes", "30", "--db", str(db), "--out", str(out), "--no-mcap", "--json"]
    child = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        _wait_for_nodes(child, db, 8)
        child.send_signal(signal.SIGTERM)
        stdout, stderr = child.communicate(timeout=120)
    finally:
        child.kill()
        child.wait()
    assert child.returncode == 0, stderr.decode()
    assert b"interrupted: ending the run" in stderr
    report = json.loads(stdout)
    assert report["end"] == "interrupted"
    assert json.loads((out / "report.json").read_text())["end"] == "interrupted"
    assert (out / "map.png").stat().st_size > 0
    # Well short of the 30 minutes, and the report counts what the store holds.
    assert 0 < report["duration_s"] < 30 * 60
    assert report["nodes"] == _visited_nodes(db) >= 8
