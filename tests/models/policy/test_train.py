"""Training on an exported folder: checkpoints, metrics, resume, frozen-backbone token cache."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from bc_factories import tiny_config

from models.datasets.bc import BCWindows, ExportSummary, load_bc_dataset
from models.policy.config import BCConfig, TrainConfig
from models.policy.network import build_backbone
from models.policy.policy import BCPolicy, load_policy
from models.policy.train import cache_tokens, parameter_groups, train_bc_policy
from topomap.errors import ConfigError

Exported = tuple[Path, ExportSummary, list[Path]]


@pytest.mark.slow
def test_training_writes_checkpoint_metrics_and_resumes(tmp_path: Path, exported: Exported) -> None:
    cfg = tiny_config()
    out = tmp_path / "run"
    result = train_bc_policy(
        exported[0], out, cfg, TrainConfig(epochs=1, batch_size=16, val_fraction=0.34)
    )
    assert result.epochs_run == 1 and result.val_windows > 0
    for name in (
        "config.json",
        "weights.safetensors",
        "stats.json",
        "train_config.json",
        "last/train_state.pt",
    ):
        assert (out / name).is_file()
    # More epochs on the same run continue from the last one.
    resumed = train_bc_policy(
        exported[0], out, cfg, TrainConfig(epochs=2, batch_size=16, val_fraction=0.34)
    )
    assert resumed.epochs_run == 1
    lines = (out / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(x)["epoch"] for x in lines] == [1, 2]
    assert load_policy(out).config == cfg


@pytest.mark.slow
def test_rerun_resumes_where_it_stopped(tmp_path: Path, exported: Exported) -> None:
    cfg = tiny_config()
    train = TrainConfig(epochs=2, batch_size=16, val_fraction=0.34)
    out = tmp_path / "run"
    train_bc_policy(exported[0], out, cfg, train)
    again = train_bc_policy(exported[0], out, cfg, train)
    assert again.epochs_run == 0
    assert [json.loads(x)["epoch"] for x in (out / "metrics.jsonl").read_text().splitlines()] == [
        1,
        2,
    ]


@pytest.mark.slow
def test_other_settings_in_the_same_folder_are_refused(tmp_path: Path, exported: Exported) -> None:
    out = tmp_path / "run"
    train_bc_policy(exported[0], out, tiny_config(), TrainConfig(epochs=1, batch_size=16))
    with pytest.raises(ConfigError, match=r"holds a run with other settings"):
        train_bc_policy(
            exported[0], out, tiny_config(code_dim=4), TrainConfig(epochs=1, batch_size=16)
        )


def test_token_cache_gives_the_same_loss_as_images(tmp_path: Path, exported: Exported) -> None:
    files = load_bc_dataset(exported[0])
    cfg = tiny_config(freeze_backbone=True)
    policy = BCPolicy(cfg, build_backbone(cfg), files.stats).eval()
    tokens = cache_tokens(files, policy, tmp_path / "tokens")
    assert isinstance(
        cache_tokens(files, policy, tmp_path / "tokens")["front"], np.memmap
    )  # reused
    with_images = BCWindows(files, cfg)
    with_tokens = BCWindows(files, cfg, tokens=tokens)
    items = [with_images[i] for i in (0, 9)], [with_tokens[i] for i in (0, 9)]
    a, b = ({k: torch.stack([it[k] for it in group]) for k in group[0]} for group in items)
    assert "tokens" in b and "images" not in b
    loss_a, _ = policy(a)
    loss_b, _ = policy(b)
    assert float(loss_b.detach()) == pytest.approx(float(loss_a.detach()), rel=1e-2)


def test_token_cache_needs_a_frozen_backbone(tmp_path: Path, exported: Exported) -> None:
    files = load_bc_dataset(exported[0])
    cfg = tiny_config()
    with pytest.raises(ConfigError, match=r"needs a frozen backbone"):
        cache_tokens(files, BCPolicy(cfg, build_backbone(cfg)), tmp_path)


def test_parameter_groups_scale_only_the_trained_backbone(exported: Exported) -> None:
    files = load_bc_dataset(exported[0])
    train = TrainConfig(learning_rate=1e-3, backbone_lr_scale=0.1)
    cfg = tiny_config()
    policy = BCPolicy(cfg, build_backbone(cfg), files.stats)
    head, backbone = parameter_groups(policy, train)
    assert head["lr"] == pytest.approx(1e-3) and backbone["lr"] == pytest.approx(1e-4)
    grouped = [id(p) for g in (head, backbone) for p in g["params"]]  # type: ignore[attr-defined]
    assert sorted(grouped) == sorted(id(p) for p in policy.parameters() if p.requires_grad)
    assert {id(p) for p in backbone["params"]} == {  # type: ignore[attr-defined]
        id(p) for p in policy.network.encoder.backbone.parameters()
    }
    frozen_cfg = tiny_config(freeze_backbone=True)
    frozen = BCPolicy(frozen_cfg, build_backbone(frozen_cfg), files.stats)
    assert len(parameter_groups(frozen, train)) == 1


@pytest.mark.slow
def test_small_backbone_lr_scale_keeps_the_backbone_near_its_start(
    tmp_path: Path, exported: Exported
) -> None:
    cfg = tiny_config()
    start = build_backbone(cfg).state_dict()
    moved = {}
    for scale in (1.0, 1e-4):
        out = tmp_path / f"run{scale}"
        train = TrainConfig(epochs=1, batch_size=8, learning_rate=1e-3, backbone_lr_scale=scale)
        train_bc_policy(exported[0], out, cfg, train)
        trained = load_policy(out / "last").network.encoder.backbone.state_dict()
        moved[scale] = max(float((trained[k] - start[k]).abs().max()) for k in start)
    assert moved[1.0] > 1e-3
    assert moved[1e-4] < 0.01 * moved[1.0]


def test_bad_backbone_lr_scale_is_refused_by_name() -> None:
    with pytest.raises(ConfigError, match=r"backbone_lr_scale=0"):
        TrainConfig(backbone_lr_scale=0)


def test_default_policy_trains_on_the_frozen_pretrained_backbone() -> None:
    from models.backbones.small import SMALL_SIM_WEIGHTS, load_small_encoder

    cfg = BCConfig()
    policy = BCPolicy(cfg, build_backbone(cfg))
    backbone = policy.network.encoder.backbone
    assert backbone.version == load_small_encoder(SMALL_SIM_WEIGHTS).version
    assert not any(p.requires_grad for p in backbone.parameters())
    assert len(parameter_groups(policy, TrainConfig())) == 1  # only reduction and fusion learn
    assert not cfg.has_motion_history
    # Uniform hindsight goals: the minimum distance and detour weighting drove no better on the
    # validation sites (benchmarks/eval_bc_sim.py), so they stay off by default.
    train = TrainConfig()
    assert (train.min_goal_m, train.detour_weight, train.goal_noise_m) == (0.0, 0.0, 0.0)


@pytest.mark.slow
def test_every_epoch_keeps_its_checkpoint(tmp_path: Path, exported: Exported) -> None:
    cfg = tiny_config()
    out = tmp_path / "run"
    train_bc_policy(exported[0], out, cfg, TrainConfig(epochs=2, batch_size=16))
    first, second = load_policy(out / "epochs" / "01"), load_policy(out / "epochs" / "02")
    last = load_policy(out / "last")
    for key, value in second.network.state_dict().items():
        assert torch.equal(value, last.network.state_dict()[key])
    assert any(
        not torch.equal(v, second.network.state_dict()[k])
        for k, v in first.network.state_dict().items()
    )
    info = json.loads((out / "epochs" / "01" / "config.json").read_text())
    assert info["epoch"] == 1


@pytest.mark.parametrize("field", ["min_goal_m", "goal_noise_m", "detour_weight"])
def test_negative_goal_settings_are_refused_by_name(field: str) -> None:
    with pytest.raises(ConfigError, match=rf"TrainConfig.{field}=-0.1 must be >= 0"):
        TrainConfig(**{field: -0.1})  # type: ignore[arg-type]
