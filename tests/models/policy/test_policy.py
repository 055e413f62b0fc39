"""π_θ: shapes, bounds, overfitting one batch, save/load, first action of the chunk."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from bc_factories import tiny_config
from safetensors.torch import load_file, save_file

from models.datasets.bc import BCWindows, ExportSummary, load_bc_dataset
from models.policy.config import BCConfig
from models.policy.network import build_backbone
from models.policy.policy import BCPolicy, load_policy, save_policy
from topomap.errors import CheckpointError, ConfigError

Exported = tuple[Path, ExportSummary, list[Path]]


def make_policy(exported: Exported, **overrides: object) -> tuple[BCPolicy, BCWindows]:
    files = load_bc_dataset(exported[0])
    cfg = tiny_config(**overrides)
    return BCPolicy(cfg, build_backbone(cfg), files.stats), BCWindows(files, cfg)


def batch_of(windows: BCWindows, indices: list[int]) -> dict[str, torch.Tensor]:
    items = [windows[i] for i in indices]
    return {k: torch.stack([it[k] for it in items]) for k in items[0]}


def test_chunk_shape_and_action_bounds(exported: Exported) -> None:
    policy, windows = make_policy(exported, omega_min_radps=-0.3, omega_max_radps=0.6)
    chunk = policy.predict_chunk(batch_of(windows, [0, 5, 17]))
    assert chunk.shape == (3, 5, 2)
    assert float(chunk[..., 0].min()) >= 0.0 and float(chunk[..., 0].max()) <= 1.0
    assert float(chunk[..., 1].min()) >= -0.3 and float(chunk[..., 1].max()) <= 0.6


@pytest.mark.slow
def test_tiny_policy_overfits_one_batch(exported: Exported) -> None:
    torch.manual_seed(0)
    policy, windows = make_policy(exported)
    batch = batch_of(windows, list(range(0, 64, 16)))
    optimiser = torch.optim.Adam(policy.parameters(), lr=3e-3)
    first = float(policy(batch)[0].detach())
    for _ in range(40):
        loss, metrics = policy(batch)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    assert metrics["loss"] < 0.1 * first
    assert set(metrics) == {"loss", "mse_v", "mse_omega", "mse_first"}


def test_dropout_is_active_in_training_only_and_keeps_checkpoint_keys(
    exported: Exported,
) -> None:
    policy, windows = make_policy(exported, dropout=0.5)
    batch = batch_of(windows, [3, 9])
    plain, _ = make_policy(exported)
    assert set(policy.state_dict()) != set(plain.state_dict())  # dropout shifts the indices
    assert len(policy.state_dict()) == len(plain.state_dict())
    policy.train()
    assert not torch.equal(policy.predict_chunk(batch), policy.predict_chunk(batch))
    policy.eval()
    assert torch.equal(policy.predict_chunk(batch), policy.predict_chunk(batch))


def test_padded_targets_do_not_count(exported: Exported) -> None:
    policy, windows = make_policy(exported)
    batch = batch_of(windows, [38, 37])  # the last windows of episode 0: padded targets
    assert bool(batch["action_is_pad"].any())
    loss, _ = policy(batch)
    batch["actions"][batch["action_is_pad"]] = 1e6
    loss_changed, _ = policy(batch)
    assert float(loss_changed.detach()) == pytest.approx(float(loss.detach()))


def test_select_action_is_first_action_of_the_chunk(exported: Exported) -> None:
    policy, windows = make_policy(exported)
    policy.eval()
    batch = batch_of(windows, [3, 9])
    action = policy.select_action(batch)
    assert policy.last_chunk is not None
    torch.testing.assert_close(action, policy.last_chunk[:, 0])
    torch.testing.assert_close(action, policy.predict_chunk(batch)[:, 0])
    policy.reset()
    assert policy.last_chunk is None


def test_save_load_gives_identical_outputs(tmp_path: Path, exported: Exported) -> None:
    policy, windows = make_policy(exported)
    policy.eval()
    batch = batch_of(windows, [1, 2, 30])
    save_policy(policy, tmp_path / "ckpt")
    loaded = load_policy(tmp_path / "ckpt")
    assert loaded.config == policy.config
    torch.testing.assert_close(
        loaded.predict_chunk(batch), policy.predict_chunk(batch), rtol=0, atol=0
    )


def test_a_folder_of_the_older_torch_format_still_loads(tmp_path: Path, exported: Exported) -> None:
    policy, windows = make_policy(exported)
    policy.eval()
    batch = batch_of(windows, [1, 2, 30])
    save_policy(policy, tmp_path / "ckpt")
    assert not (tmp_path / "ckpt" / "weights.pt").exists()
    state = load_file(tmp_path / "ckpt" / "weights.safetensors")
    torch.save(state, tmp_path / "ckpt" / "weights.pt")
    (tmp_path / "ckpt" / "weights.safetensors").unlink()
    loaded = load_policy(tmp_path / "ckpt")
    torch.testing.assert_close(
        loaded.predict_chunk(batch), policy.predict_chunk(batch), rtol=0, atol=0
    )
    (tmp_path / "ckpt" / "weights.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match=r"weights.pt: cannot read"):
        load_policy(tmp_path / "ckpt")


def test_load_lists_missing_and_unexpected_keys(tmp_path: Path, exported: Exported) -> None:
    policy, _ = make_policy(exported)
    save_policy(policy, tmp_path / "ckpt")
    state = load_file(tmp_path / "ckpt" / "weights.safetensors")
    state["extra.weight"] = state.pop("mlp.0.weight")
    save_file(state, tmp_path / "ckpt" / "weights.safetensors")
    with pytest.raises(
        CheckpointError,
        match=r"missing keys \['mlp.0.weight'\]; unexpected keys \['extra.weight'\]",
    ):
        load_policy(tmp_path / "ckpt")


def test_load_rejects_another_checkpoint_version(tmp_path: Path) -> None:
    (tmp_path / "config.json").write_text('{"checkpoint_version": 7, "kind": "bc"}')
    with pytest.raises(CheckpointError, match=r"checkpoint_version=7"):
        load_policy(tmp_path)


def test_config_validation_names_the_field() -> None:
    with pytest.raises(
        ConfigError, match=r"backbone='resnet'; choose one of \('small', 'dinov2-s14'\)"
    ):
        BCConfig(backbone="resnet")
    with pytest.raises(ConfigError, match=r"image_size_px=50"):
        BCConfig(image_size_px=50)
    with pytest.raises(ConfigError, match=r"unknown BCConfig field\(s\) \['h'\]"):
        BCConfig.from_dict({"h": 5})
    assert BCConfig.from_dict(BCConfig().to_dict()) == BCConfig()


def test_dinov2_without_weights_says_what_to_pass() -> None:
    with pytest.raises(ConfigError, match=r"needs --weights FILE"):
        build_backbone(BCConfig(backbone="dinov2-s14", embed_dim=384, image_size_px=224))


@pytest.mark.parametrize("has_motion_history", [True, False])
def test_motion_history_switch_decides_whether_velocities_and_past_actions_count(
    exported: Exported, has_motion_history: bool
) -> None:
    policy, windows = make_policy(exported, has_motion_history=has_motion_history)
    policy.eval()
    batch = batch_of(windows, [6, 12])
    assert not bool(batch["past_action_is_pad"].all())
    moved = {
        **batch,
        "delta_poses": batch["delta_poses"] + 0.5,
        "past_actions": batch["past_actions"].flip(-1) + 0.3,
    }
    same = torch.allclose(policy.predict_chunk(batch), policy.predict_chunk(moved))
    assert same is not has_motion_history
    other_goal = {**batch, "goal_robot": batch["goal_robot"] + torch.tensor([0.0, 2.0, 0.0])}
    assert not torch.allclose(policy.predict_chunk(batch), policy.predict_chunk(other_goal))


def test_dinov2_refuses_the_small_backbones_image_size() -> None:
    with pytest.raises(ConfigError, match=r"takes 224 px images .* not image_size_px=112"):
        BCConfig(backbone="dinov2-s14", embed_dim=384, image_size_px=112)
