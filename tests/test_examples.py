"""The numbered scripts in examples/ run as a user runs them and print real results."""

from __future__ import annotations

import ast
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"


def run_example(name: str, tmp_path: Path, *args: str) -> tuple[str, Path]:
    """Run ``examples/NAME`` from a temporary folder with ``--out``; its stdout and that folder."""
    out = tmp_path / "out"
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / name), "--out", str(out), *args],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip
    assert done.returncode == 0, f"{name} failed:\n{done.stdout}\n{done.stderr}"
    return done.stdout, out


def number(pattern: str, text: str) -> float:
    found = re.search(pattern, text)
    assert found is not None, f"no {pattern!r} in:\n{text}"
    return float(found.group(1))


def test_every_example_is_numbered_documented_and_tested() -> None:
    scripts = sorted(EXAMPLES.glob("*.py"))
    assert [p.name[:2] for p in scripts] == [f"{i:02d}" for i in range(1, len(scripts) + 1)]
    tested = set(re.findall(r'"(\d\d_\w+\.py)"', Path(__file__).read_text()))
    for path in scripts:
        module = ast.parse(path.read_text())
        assert ast.get_docstring(module), f"{path.name} has no docstring"
        assert path.name in tested, f"{path.name} is not run by a test"
        code_lines = module.body[-1].end_lineno - module.body[0].end_lineno  # after the docstring
        assert code_lines <= 60, f"{path.name}: {code_lines} lines is no short example"


@pytest.mark.slow
def test_01_builds_the_sample_map_and_reads_it_back(tmp_path: Path) -> None:
    text, out = run_example("01_build_map.py", tmp_path)
    visited = number(r"(\d+) visited nodes", text)
    assert visited >= 20  # a minute of driving at about 0.6 m/s, a node every metre
    assert number(r"(\d+) frontier nodes", text) > 0
    assert number(r"(\d+) edges by kind", text) > visited
    assert "'driven': " + str(int(visited) - 1) in text  # one recording: a chain of driven edges
    assert (out / "sample.sqlite").is_file()


@pytest.mark.slow
def test_02_projects_a_node_where_the_ingest_stored_it(tmp_path: Path) -> None:
    text, out = run_example("02_project_node.py", tmp_path)
    assert number(r"visible in (\d+) of node", text) >= 1
    result = json.loads((out / "projection.json").read_text())
    seen = [c for c in result["cameras"] if c["visible"]]
    assert seen and all(c["stored_pixel"] == pytest.approx(c["pixel"], abs=0.1) for c in seen)
    assert all(c["stored_pixel"] is None for c in result["cameras"] if not c["visible"])


@pytest.mark.slow
def test_03_scores_the_sample_map_with_the_shipped_trav(tmp_path: Path) -> None:
    text, _ = run_example("03_score_edges.py", tmp_path)
    assert number(r"Trav_θ scored (\d+) edges", text) > 50
    assert number(r"largest difference from check.json over \d+ edges: ([\d.]+)", text) < 0.01
    assert re.search(r"edge states at threshold 0\.845: \{'traversable': \d+", text)


@pytest.mark.slow
def test_04_ground_truth_labels_shorten_the_planned_path(tmp_path: Path) -> None:
    text, _ = run_example("04_plan_path.py", tmp_path)
    driven = number(r"as built \(driven edges only\): \d+ edges, ([\d.]+) m", text)
    labelled = number(r"with the ground-truth labels: \d+ edges, ([\d.]+) m", text)
    assert number(r"labelled (\d+) edges", text) > 50
    assert 0 < labelled < driven


@pytest.mark.slow
def test_05_explores_the_sample_site_for_a_minute(tmp_path: Path) -> None:
    text, out = run_example("05_explore_sim.py", tmp_path)
    assert "time limit" in text or "no reachable frontier left" in text
    assert number(r"(\d+) nodes", text) >= 5
    assert number(r"([\d.]+) m driven", text) > 3.0
    assert number(r"coverage (\d+)%", text) > 0
    assert (out / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
