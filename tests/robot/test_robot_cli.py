from __future__ import annotations

import json
from pathlib import Path

import pytest

from robot.cli import sim_label, sim_record
from topomap.cli import main
from topomap.errors import ConfigError, StoreError
from topomap.model import Traversability, combine_image_level
from topomap.resources import SIM_ROBOT
from topomap.store import ORACLE_ANNOTATOR, Store


@pytest.mark.slow
def test_sim_record_then_ingest_then_oracle_labels(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "drive.bag"
    sim_record(site=11, out=out, minutes=0.4, size="14x14", format="bag")
    printed = capsys.readouterr().out
    assert "on site sim-11-14x14" in printed
    assert out.is_file()
    assert (tmp_path / "drive.bag.site.png").is_file()
    assert (
        json.loads((tmp_path / "drive.bag.site.geojson").read_text())["type"] == "FeatureCollection"
    )
    db = tmp_path / "map.sqlite"
    # The README's workflow: ingest without --site names the site from the .sim.json sidecar.
    ingest = ["ingest", str(out), "--db", str(db), "--robot", str(SIM_ROBOT), "--map", "m"]
    assert main(ingest) == 0
    capsys.readouterr()
    sim_label(db=str(db), map="m", json_output=True)
    result = json.loads(capsys.readouterr().out)
    assert result["site"] == "sim-11-14x14"
    with Store.open(db, create=False) as store:
        info = store.get_map("m")
        labels = store.labels(info.id)
        image_labels = store.image_labels(info.id)
        topo = store.load_map(info.id)
    assert labels, "a 24 s drive has neighbour edges that see each other"
    assert {lab.annotator for lab in labels} == {ORACLE_ANNOTATOR}
    assert len(labels) == sum(result["labels"].values())
    assert all(0 <= lab.edge_index < topo.num_edges for lab in labels)
    # Every edge label comes with its images' own verdicts, and combines them (Definition 2).
    by_edge: dict[int, list[Traversability]] = {}
    for view in image_labels:
        by_edge.setdefault(view.edge_index, []).append(view.state)
    assert {lab.edge_index: lab.state for lab in labels} == {
        edge: combine_image_level(states) for edge, states in by_edge.items()
    }


def test_sim_record_rejects_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"--size '20'"):
        sim_record(site=1, out=tmp_path / "x", size="20")
    with pytest.raises(ConfigError, match=r"--minutes -1"):
        sim_record(site=1, out=tmp_path / "x", minutes=-1)
    with pytest.raises(ConfigError, match=r"action_noise_omega_radps=-0.3 must be >= 0"):
        sim_record(site=1, out=tmp_path / "x", action_noise=(0.1, -0.3, 1.0))


def test_sim_label_needs_a_simulated_site(tmp_path: Path) -> None:
    db = tmp_path / "map.sqlite"
    with pytest.raises(StoreError):
        sim_label(db=db, map="none")


@pytest.mark.slow
def test_eval_bc_drives_a_policy_checkpoint_in_the_simulator(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from models.policy.config import BCConfig
    from models.policy.network import build_backbone
    from models.policy.policy import BCPolicy, save_policy

    config = BCConfig(
        image_size_px=56, embed_dim=16, reduce_dims=(8, 4), code_dim=8, hidden_dim=64,
        hidden_layers=1, freeze_backbone=False,
    )  # fmt: skip
    save_policy(BCPolicy(config, build_backbone(config, is_random_init=True)), tmp_path / "bc")
    trials = tmp_path / "trials.json"
    args = ["eval", "bc", "--model", str(tmp_path / "bc"), "--sim", "3", "--goals", "1"]
    assert main([*args, "--timeout-s", "0.4", "--json", "--trials-out", str(trials)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["success_rate"] == 0.0 and "trials" not in summary
    assert len(json.loads(trials.read_text())["trials"]) == 1
