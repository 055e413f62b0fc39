from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

from models.backbones.pretrain import (
    PretrainConfig,
    load_patch_data,
    pretrain_backbone,
)
from models.backbones.small import (
    SMALL_SIM_DEEP_WEIGHTS,
    SMALL_SIM_WEIGHTS,
    SmallEncoder,
    SmallLayout,
    load_small_encoder,
    read_small_layout,
    read_small_metadata,
    save_small_encoder,
    shipped_small_weights,
)
from models.datasets.patches import PatchDataError
from models.policy.config import BCConfig
from models.policy.network import build_backbone as build_policy_backbone
from models.trav.config import BackboneKind, TravConfig
from models.trav.network import build_backbone as build_trav_backbone
from topomap.errors import ConfigError

CLASSES = ["ground", "trunk", "log", "rock", "brush", "water", "canopy", "sky"]


def _write_patch_data(root: Path, seeds: list[int], images_per_site: int = 6) -> None:
    """Patch data whose targets follow the pixels: red patches are 'rock' and unsafe, far;
    green-brown ones are 'ground' and safe, near."""
    rng = np.random.default_rng(0)
    shards = []
    for seed in seeds:
        is_rock = rng.uniform(size=(images_per_site, 16, 16)) < 0.3
        colour = np.where(is_rock[..., None], [200, 40, 40], [90, 110, 60]).astype(np.uint8)
        images = np.repeat(np.repeat(colour, 14, axis=1), 14, axis=2)  # (N, 224, 224, 3)
        fractions = np.zeros((images_per_site, 16, 16, len(CLASSES)), dtype=np.float16)
        fractions[..., 3] = is_rock
        fractions[..., 0] = ~is_rock
        ones = np.ones((images_per_site, 16, 16), dtype=np.float16)
        np.savez_compressed(
            root / f"site-{seed}.npz",
            images=images,
            class_fraction=fractions,
            log_depth=np.where(is_rock, 1.5, 0.5).astype(np.float16),
            depth_valid=ones,
            safe=(~is_rock).astype(np.float16),
            safe_valid=ones,
        )
        shards.append({"file": f"site-{seed}.npz", "seed": seed, "images": images_per_site})
    info = {"format_version": 1, "classes": CLASSES, "shards": shards, "digest": "0123456789abcdef"}
    (root / "info.json").write_text(json.dumps(info))


@pytest.mark.slow
def test_tiny_pretraining_lowers_the_loss_and_saves_metadata(tmp_path: Path) -> None:
    _write_patch_data(tmp_path, [5000, 5001, 5002])
    losses: list[float] = []
    config = PretrainConfig(
        epochs=6, batch_size=6, learning_rate=3e-3, val_sites=1, is_augmented=False
    )
    out = tmp_path / "w.safetensors"
    result = pretrain_backbone(
        tmp_path, out, config, on_epoch=lambda r: losses.append(r.train_loss)
    )
    assert len(losses) == 6
    assert losses[-1] < 0.5 * losses[0]
    assert result.metrics["val_safe_accuracy"] > 0.9
    meta = read_small_metadata(out)
    assert meta["embed_dim"] == 64
    assert meta["data_digest"] == "0123456789abcdef"
    assert meta["train_sites"] == "5000-5001 (2)"
    assert meta["val_sites"] == "5002-5002 (1)"
    assert json.loads(out.with_suffix(".json").read_text())["best_epoch"] == result.best_epoch


def test_saved_encoder_loads_to_identical_tokens(tmp_path: Path) -> None:
    encoder = SmallEncoder(32, seed=5).eval()
    path = tmp_path / "enc.safetensors"
    save_small_encoder(encoder, path, {"note": "test"})
    loaded = load_small_encoder(path).eval()
    images = torch.rand(2, 3, 224, 224, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        assert torch.equal(encoder.encode(images), loaded.encode(images))
    assert loaded.version == encoder.version
    assert loaded.embed_dim == 32


def test_a_deeper_layout_is_recorded_and_rebuilt_from_the_file(tmp_path: Path) -> None:
    layout = SmallLayout(embed_dim=24, stem_width=16, fine_blocks=1, blocks=3)
    encoder = SmallEncoder(24, seed=2, layout=layout).eval()
    assert len(encoder.fine) == 1 and len(encoder.blocks) == 3
    path = tmp_path / "deep.safetensors"
    save_small_encoder(encoder, path)
    assert read_small_layout(path) == layout
    loaded = load_small_encoder(path).eval()
    images = torch.rand(2, 3, 224, 224, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        tokens = loaded.encode(images)
        assert torch.equal(encoder.encode(images), tokens)
    assert tokens.shape == (2, 256, 24)
    with pytest.raises(ConfigError, match=r"deep.safetensors have the layout .*fine_blocks=1"):
        load_small_encoder(path, layout=SmallLayout(embed_dim=24, stem_width=16))
    config = TravConfig(backbone=BackboneKind.SMALL).with_small_layout(layout)
    assert config.small_layout == layout and config.embed_dim == 24
    assert build_trav_backbone(config, path).version == encoder.version


def test_files_older_than_the_layout_take_the_default_layout(tmp_path: Path) -> None:
    path = tmp_path / "old.safetensors"
    state = {k: v.contiguous() for k, v in SmallEncoder(64, seed=1).state_dict().items()}
    meta = {"topomap": json.dumps({"format": "topomap-small-encoder-1", "embed_dim": 64})}
    save_file(state, str(path), metadata=meta)
    assert load_small_encoder(path).layout == SmallLayout()
    with pytest.raises(ConfigError, match=r"blocks=-1 must be >= 0"):
        SmallLayout(blocks=-1)
    bad = tmp_path / "bad.safetensors"
    meta = {"topomap": json.dumps({"format": "topomap-small-encoder-1", "blocks": "two"})}
    save_file(state, str(bad), metadata=meta)
    with pytest.raises(ConfigError, match=r"bad.safetensors: blocks 'two' is not valid"):
        load_small_encoder(bad)


def test_missing_weight_file_is_a_config_error_naming_it(tmp_path: Path) -> None:
    missing = tmp_path / "nope.safetensors"
    with pytest.raises(ConfigError, match=r"nope.safetensors not found"):
        load_small_encoder(missing)
    config = TravConfig(backbone=BackboneKind.SMALL, embed_dim=64)
    with pytest.raises(ConfigError, match=r"nope.safetensors not found"):
        build_trav_backbone(config, missing)
    with pytest.raises(ConfigError, match=r"nope.safetensors not found"):
        build_policy_backbone(BCConfig(), missing)


def test_mismatched_weight_files_are_config_errors(tmp_path: Path) -> None:
    narrow = tmp_path / "narrow.safetensors"
    save_small_encoder(SmallEncoder(16), narrow)
    with pytest.raises(
        ConfigError, match=r"narrow.safetensors give 16-wide tokens but embed_dim=64"
    ):
        build_trav_backbone(TravConfig(backbone=BackboneKind.SMALL, embed_dim=64), narrow)
    state = SmallEncoder(64).state_dict()
    state["stem.weight"] = torch.zeros(32, 3, 5, 5)
    del state["patchify.bias"]
    bad = tmp_path / "bad.safetensors"
    meta = {"topomap": json.dumps({"format": "topomap-small-encoder-1", "embed_dim": 64})}
    save_file({k: v.contiguous() for k, v in state.items()}, str(bad), metadata=meta)
    with pytest.raises(
        ConfigError, match=r"missing \['patchify.bias'\].*stem.weight: \(32, 3, 5, 5\)"
    ):
        load_small_encoder(bad)
    foreign = tmp_path / "foreign.safetensors"
    save_file({"x": torch.zeros(2)}, str(foreign))
    with pytest.raises(ConfigError, match=r"foreign.safetensors: metadata 'topomap' None"):
        load_small_encoder(foreign)
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(b"not a safetensors file")
    with pytest.raises(ConfigError, match=r"garbage.safetensors: not a safetensors file"):
        load_small_encoder(garbage)


def test_small_backbone_loads_the_shipped_weights_by_default() -> None:
    shipped = load_small_encoder(SMALL_SIM_WEIGHTS)
    random_init = SmallEncoder(64)
    trav = build_trav_backbone(TravConfig(backbone=BackboneKind.SMALL, embed_dim=64), None)
    policy = build_policy_backbone(BCConfig())
    assert isinstance(trav, SmallEncoder) and isinstance(policy, SmallEncoder)
    assert trav.version == shipped.version == policy.version
    assert shipped.version != random_init.version
    meta = read_small_metadata(SMALL_SIM_WEIGHTS)
    assert meta["val_sites"], "the shipped weights were validated on held-out sites"
    seeds = str(meta["train_sites"]).split(" ")[0].split("-")
    assert int(seeds[0]) >= 5000, "pre-training sites stay clear of the evaluation sites"


def test_each_shipped_layout_has_its_file() -> None:
    deep = read_small_layout(SMALL_SIM_DEEP_WEIGHTS)
    assert deep.embed_dim == 96 and deep.fine_blocks == 2 and deep.blocks == 4
    assert shipped_small_weights(deep) == SMALL_SIM_DEEP_WEIGHTS
    assert shipped_small_weights(SmallLayout()) == SMALL_SIM_WEIGHTS
    with pytest.raises(ConfigError, match=r"no shipped small-backbone weights .*pass --weights"):
        shipped_small_weights(SmallLayout(embed_dim=8))
    config = TravConfig(backbone=BackboneKind.SMALL).with_small_layout(deep)
    trav = build_trav_backbone(config, None)
    assert isinstance(trav, SmallEncoder) and trav.layout == deep
    assert trav.version == load_small_encoder(SMALL_SIM_DEEP_WEIGHTS).version
    meta = read_small_metadata(SMALL_SIM_DEEP_WEIGHTS)
    assert int(str(meta["train_sites"]).split("-")[0]) >= 5000, "clear of evaluation sites"


def test_random_init_stays_available() -> None:
    config = TravConfig(backbone=BackboneKind.SMALL, embed_dim=64)
    trav = build_trav_backbone(config, None, is_random_init=True)
    policy = build_policy_backbone(BCConfig(seed=3), is_random_init=True)
    assert isinstance(trav, SmallEncoder) and isinstance(policy, SmallEncoder)
    assert trav.version == SmallEncoder(64).version
    assert policy.version == SmallEncoder(64, seed=3).version


def test_patch_data_errors_name_the_folder(tmp_path: Path) -> None:
    with pytest.raises(PatchDataError, match=r"info.json: no info.json"):
        load_patch_data(tmp_path, 1)
    _write_patch_data(tmp_path, [5000])
    with pytest.raises(PatchDataError, match=r"1 sites; need more than the 1 held out"):
        load_patch_data(tmp_path, 1)


def test_policy_width_without_pretrained_weights_falls_back_loudly(
    caplog: pytest.LogCaptureFixture,
) -> None:
    with caplog.at_level("WARNING", logger="models.policy.network"):
        backbone = build_policy_backbone(BCConfig(embed_dim=16, seed=2))
    assert isinstance(backbone, SmallEncoder)
    assert backbone.version == SmallEncoder(16, seed=2).version
    assert "no pre-trained small backbone of width 16" in caplog.text
