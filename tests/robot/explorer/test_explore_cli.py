from __future__ import annotations

import json
from pathlib import Path
from typing import get_args

import pytest

from robot.explore_cli import SelectionName, explore
from topomap.errors import ConfigError
from topomap.planning.heuristic import Selection
from topomap.store import Store


@pytest.mark.slow
def test_explore_sim_writes_report_picture_config_and_prints_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    db = tmp_path / "explore.sqlite"
    explore(db=str(db), out=out, sim=5, size="10x10", max_minutes=4.0, json=True, oracle=True)
    printed = json.loads(capsys.readouterr().out)
    saved = json.loads((out / "report.json").read_text())
    assert printed == saved
    for key in ("coverage", "reachable_cells", "visited_cells", "distance_m", "duration_s"):
        assert key in printed
    assert set(printed["interventions"]) == {"traversability", "bc", "other"}
    assert printed["selection"] == "kinematic"
    assert printed["models"] == {"trav": "oracle", "bc": "oracle"} and printed["is_upper_bound"]
    rates = printed["interventions_per_100m"]
    assert set(rates) == {"traversability", "bc", "other", "total"}
    total = sum(printed["interventions"].values())
    assert rates["total"] == pytest.approx(100 * total / printed["distance_m"], abs=0.01)
    assert printed["area_m2"] == 100.0 and printed["cell_area_m2"] == 4.0  # 10 x 10 m, λ = 2 m
    assert (out / "map.png").read_bytes()[:4] == b"\x89PNG"
    config = json.loads((out / "config.json").read_text())
    assert config["site_seed"] == 5 and config["trav"] == "oracle" and config["zone_cells"] == 5
    with Store.open(db) as store:
        info = store.get_map("explore-sim-5-10x10-kinematic")
        built = store.load_built(info.id)
    assert built is not None and int(built.topo.visited_mask.sum()) == printed["nodes"]


def test_explore_needs_exactly_one_robot(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"exactly one of --sim SEED and --ros1"):
        explore(db=str(tmp_path / "x.sqlite"), out=tmp_path / "x")
    with pytest.raises(ConfigError, match=r"--ros1 needs trained models"):
        explore(db=str(tmp_path / "x.sqlite"), out=tmp_path / "x", ros1="http://localhost:1")


def test_explore_rejects_contradicting_model_choices(tmp_path: Path) -> None:
    db, out = str(tmp_path / "x.sqlite"), tmp_path / "x"
    with pytest.raises(ConfigError, match=r"--oracle contradicts --trav runs/A"):
        explore(db=db, out=out, sim=5, oracle=True, trav="runs/A")
    with pytest.raises(ConfigError, match=r"--ros1 needs trained models"):
        explore(db=db, out=out, ros1="http://localhost:1", trav="oracle", bc="oracle")
    with pytest.raises(ConfigError, match=r"--trav no-such-model: no such checkpoint folder"):
        explore(db=db, out=out, sim=5, trav="no-such-model", bc="oracle")


@pytest.mark.slow
def test_explore_sim_uses_the_shipped_models_by_default(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from models.shipped import SHIPPED_BC, SHIPPED_TRAV

    out = tmp_path / "run"
    explore(db=str(tmp_path / "x.sqlite"), out=out, sim=5, size="10x10", max_minutes=0.5)
    text = capsys.readouterr().out
    assert f"models: trav {SHIPPED_TRAV}, bc {SHIPPED_BC}" in text and "upper bound" not in text
    report = json.loads((out / "report.json").read_text())
    assert report["models"] == {"trav": str(SHIPPED_TRAV), "bc": str(SHIPPED_BC)}
    assert report["is_upper_bound"] is False
    config = json.loads((out / "config.json").read_text())
    assert config["trav"] == str(SHIPPED_TRAV) and config["bc"] == str(SHIPPED_BC)


def test_plan_threshold_must_be_a_probability_or_model(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"--plan-threshold high: give a probability"):
        explore(db=str(tmp_path / "x.sqlite"), out=tmp_path / "x", sim=5, plan_threshold="high")


def test_every_selection_can_be_chosen_on_the_command_line() -> None:
    assert get_args(SelectionName) == tuple(s.value for s in Selection)


def test_paper_gives_the_papers_planner_and_contradicts_the_tuning_options(
    tmp_path: Path,
) -> None:
    from robot.explore_cli import _tuning
    from robot.explore_run import ExploreTuning, explorer_config
    from topomap.planning.explore import ExploreConfig
    from topomap.resources import SIM_ROBOT
    from topomap.robot_config import load_robot_config

    inf = float("inf")
    assert _tuning(True, inf, incident_radius_m=None) == ExploreTuning.paper()
    paper_tuning = ExploreTuning.paper()
    assert paper_tuning.incident_radius_m == 0.0 == paper_tuning.confidence_cost_m
    assert paper_tuning.recheck_p == 0.0
    default = _tuning(False, inf, incident_radius_m=None, recheck_p=None)
    assert default == ExploreTuning() and default.incident_radius_m > 0
    assert _tuning(
        False, 8.0, incident_radius_m=0.0, confidence_cost_m=1.5, recheck_p=0.3
    ) == ExploreTuning(stall_s=8.0, confidence_cost_m=1.5, incident_radius_m=0.0, recheck_p=0.3)
    robot = load_robot_config(SIM_ROBOT)
    config = explorer_config(robot, Selection.KINEMATIC, 30.0, 5.0, is_realtime=False)
    assert config.explore.incident_radius_m == ExploreConfig().incident_radius_m > 0
    paper = explorer_config(
        robot, Selection.KINEMATIC, 30.0, 5.0, is_realtime=False, tuning=ExploreTuning.paper()
    )
    assert paper.explore.incident_radius_m == 0.0 and paper.explore.confidence_cost_m == 0.0
    assert paper.explore.recheck_p == 0.0
    db, out = str(tmp_path / "x.sqlite"), tmp_path / "x"
    with pytest.raises(ConfigError, match=r"--paper contradicts --incident-radius-m 0.3"):
        explore(db=db, out=out, sim=5, paper=True, incident_radius_m=0.3)
    with pytest.raises(ConfigError, match=r"--paper contradicts --stall-s 5.0"):
        explore(db=db, out=out, sim=5, paper=True, stall_s=5.0)
    with pytest.raises(ConfigError, match=r"--paper contradicts --stall-s 5.0, --recheck-p 0.4"):
        explore(db=db, out=out, sim=5, paper=True, stall_s=5.0, recheck_p=0.4)
    assert not out.exists()
