"""Trav_θ network: shapes, goal encodings, overfitting, checkpoints, bf16, feature caches."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import cast

import numpy as np
import pytest
import torch
from torch.nn import functional

from models.backbones.base import PatchEncoder
from models.backbones.dinov2 import DinoV2Encoder
from models.backbones.small import SmallEncoder, SmallLayout
from models.features import FeatureCache, cached_tokens, encode_images, tokens_namespace
from models.trav.checkpoint import load_trav_checkpoint, save_trav_checkpoint
from models.trav.config import PAPER_HEAD, BackboneKind, GoalEncoding, Precision, TravConfig
from models.trav.network import TravHead, TravModel, encode_goal
from models.trav.predict import TravPredictor
from topomap.errors import CheckpointError, ConfigError


def small_config(encoding: GoalEncoding = GoalEncoding.PATCH_DEPTH) -> TravConfig:
    return TravConfig(
        backbone=BackboneKind.SMALL,
        embed_dim=64,
        goal_encoding=encoding,
        hidden_dim=32,
        hidden_layers=1,
        freeze_backbone=False,
        **PAPER_HEAD,
    )


def batch(n: int, width: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.rand((n, 3, 224, 224), generator=g), torch.rand((n, width), generator=g) * 3


@pytest.mark.parametrize("encoding", list(GoalEncoding))
def test_shapes_follow_the_paper(encoding: GoalEncoding) -> None:
    config = small_config(encoding)
    model = TravModel(config, SmallEncoder(64))
    images, goal = batch(2, encoding.width)
    tokens = model.encode(images)
    assert tokens.shape == (2, 256, 64)
    assert model.head.reduce_tokens(tokens).shape == (2, 2560)
    assert model(images, goal).shape == (2, 2)
    dino = TravHead(TravConfig(**PAPER_HEAD))
    assert dino.reduce_tokens(torch.zeros(3, 256, 384)).shape == (3, 2560)
    assert dino.mlp[0].in_features == 2560 + 256


def test_patch_depth_goal_marks_the_patch_of_the_pixel() -> None:
    goal = torch.tensor([[0.3, -0.2, 2.5], [0.0, 0.0, 1.0]])
    pixel = torch.tensor([[100.0, 30.0], [223.9, 223.9]])
    wh = torch.tensor([[224.0, 224.0], [224.0, 224.0]])
    out = encode_goal(goal, pixel, wh, GoalEncoding.PATCH_DEPTH)
    assert out.shape == (2, 256)
    assert out[0, 2 * 16 + 7] == pytest.approx(2.5)  # row 30/14 -> 2, column 100/14 -> 7
    assert out[1, 255] == pytest.approx(1.0)
    assert int((out != 0).sum()) == 2
    xyz = encode_goal(goal, pixel, wh, GoalEncoding.CAMERA_XYZ)
    assert torch.equal(xyz, goal)


@pytest.mark.parametrize(("flat", "pooling"), [(True, False), (True, True), (False, True)])
def test_split_first_layer_equals_the_plain_head(flat: bool, pooling: bool) -> None:
    head = TravHead(
        TravConfig(
            hidden_dim=64, has_flat_features=flat, has_goal_pooling=pooling, has_target_kind=False
        )
    ).eval()
    g = torch.Generator().manual_seed(1)
    reduced = torch.randn((5, 2560), generator=g)
    goal = torch.rand((5, 256), generator=g)
    with torch.no_grad():
        plain = head.classify(reduced, goal)
        pooled = head.pool_at_goal(reduced, goal) if pooling else None
        split = head.classify_projected(head.project_images(reduced), goal, pooled)
    torch.testing.assert_close(split, plain, atol=1e-5, rtol=1e-5)
    assert head.mlp[0].in_features == (2560 if flat else 0) + 256 + (110 if pooling else 0)


def slow_pooling(reduced: torch.Tensor, patch: int, radius: int = 1) -> torch.Tensor:
    """Reference: loops over the (2 r + 1)^2 neighbourhood and the route, patch by patch."""
    grid = reduced.reshape(10, 16, 16)
    row, col = divmod(patch, 16)
    local = []
    for dr in range(-radius, radius + 1):
        for dc in range(-radius, radius + 1):
            r, c = row + dr, col + dc
            inside = 0 <= r < 16 and 0 <= c < 16
            local.append(grid[:, r, c] if inside else torch.zeros(10))
    route = torch.stack([grid[:, r, col] for r in range(row, 16)], dim=1)  # (10, rows)
    return torch.cat([torch.cat(local), route.amax(1), route.amin(1)])


@pytest.mark.parametrize("radius", [1, 2])
@pytest.mark.parametrize("patch", [0, 15, 7 * 16 + 3, 255, 14 * 16 + 9])
def test_goal_pooling_reads_the_goal_neighbourhood_and_its_route(patch: int, radius: int) -> None:
    head = TravHead(TravConfig(**PAPER_HEAD | {"has_goal_pooling": True}, pool_radius=radius))
    g = torch.Generator().manual_seed(patch)
    reduced = torch.randn((3, 2560), generator=g)
    goal = torch.zeros((3, 256))
    goal[:, patch] = torch.tensor([0.7, 2.0, 3.1])
    pooled = head.pool_at_goal(reduced, goal)
    side = 2 * radius + 1
    assert pooled.shape == (3, (side * side + 2) * 10)
    for b in range(3):
        torch.testing.assert_close(pooled[b], slow_pooling(reduced[b], patch, radius))
    tables = head.pooling_tables(reduced)
    assert tables.shape == (3, (16 + 2 * radius) ** 2 + 2 * 256, 10)
    gathered = head.pool_from_tables(tables, torch.tensor([2, 0, 1]), goal)
    torch.testing.assert_close(gathered, pooled[[2, 0, 1]])


def test_goal_pooling_sees_an_obstacle_on_the_route_only() -> None:
    head = TravHead(TravConfig(**PAPER_HEAD | {"has_goal_pooling": True}))
    reduced = torch.zeros((1, 10, 16, 16))
    reduced[0, 4, 12, 5] = 9.0  # an "obstacle" channel, row 12, column 5
    reduced = reduced.flatten(1)
    goal = torch.zeros((3, 256))
    goal[0, 8 * 16 + 5] = 2.5  # above it: the route runs through it
    goal[1, 8 * 16 + 9] = 2.5  # another column
    goal[2, 13 * 16 + 5] = 1.0  # below it: the robot does not pass it
    pooled = head.pool_at_goal(reduced.expand(3, -1), goal)
    route_max = pooled[:, 90:100]
    assert route_max[:, 4].tolist() == [9.0, 0.0, 0.0]


def test_goal_pooling_needs_the_patch_depth_encoding() -> None:
    with pytest.raises(ConfigError, match="has_goal_pooling needs goal_encoding='patch-depth'"):
        TravConfig(goal_encoding=GoalEncoding.CAMERA_XYZ, has_goal_pooling=True)
    with pytest.raises(ConfigError, match="has_flat_features=False needs has_goal_pooling"):
        TravConfig(has_flat_features=False, has_goal_pooling=False)
    old = TravConfig.from_dict({"backbone": "small", "embed_dim": 64})
    assert not old.has_goal_pooling  # checkpoints written before the field: the paper's head


@pytest.mark.slow
def test_tiny_model_overfits_one_batch() -> None:
    torch.manual_seed(0)
    model = TravModel(small_config(), SmallEncoder(64))
    images, goal = batch(4, 256)
    labels = torch.tensor([0, 1, 1, 0])
    optimiser = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(25):
        loss = functional.cross_entropy(model(images, goal), labels)
        optimiser.zero_grad()
        loss.backward()  # type: ignore[no-untyped-call]
        optimiser.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.1 < losses[0]
    assert torch.equal(model(images, goal).argmax(1), labels)


def test_checkpoint_round_trip_gives_identical_outputs(tmp_path: Path) -> None:
    model = TravModel(small_config(), SmallEncoder(64, seed=4)).eval()
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.01)
    save_trav_checkpoint(tmp_path / "ck", model, backbone_weights=None, meta={}, stats={"a": 1})
    loaded = load_trav_checkpoint(tmp_path / "ck")
    images, goal = batch(3, 256)
    with torch.no_grad():
        torch.testing.assert_close(loaded.model(images, goal), model(images, goal), atol=0, rtol=0)
    assert loaded.stats == {"a": 1}


def test_checkpoint_of_a_deeper_small_backbone_round_trips(tmp_path: Path) -> None:
    layout = SmallLayout(embed_dim=32, stem_width=16, fine_blocks=1, blocks=3)
    config = small_config().with_small_layout(layout)
    model = TravModel(config, SmallEncoder(32, seed=6, layout=layout)).eval()
    save_trav_checkpoint(tmp_path / "ck", model, backbone_weights=None, meta={}, stats={})
    loaded = load_trav_checkpoint(tmp_path / "ck")
    assert cast(SmallEncoder, loaded.model.backbone).layout == layout
    images, goal = batch(2, 256)
    with torch.no_grad():
        torch.testing.assert_close(loaded.model(images, goal), model(images, goal), atol=0, rtol=0)


@pytest.mark.slow
def test_frozen_dinov2_checkpoint_keeps_only_the_head_and_checks_the_digest(
    tmp_path: Path,
) -> None:
    encoder = DinoV2Encoder()
    with torch.no_grad():
        for i, p in enumerate(encoder.parameters()):
            p.copy_(torch.randn(p.shape, generator=torch.Generator().manual_seed(i)) * 0.02)
    weights = tmp_path / "dinov2_vits14_pretrain.pth"
    torch.save(encoder.state_dict(), weights)
    model = TravModel(TravConfig(hidden_dim=32, **PAPER_HEAD), encoder).eval()
    save_trav_checkpoint(tmp_path / "ck", model, backbone_weights=weights, meta={}, stats={})
    loaded = load_trav_checkpoint(tmp_path / "ck")
    images, goal = batch(1, 256)
    with torch.no_grad():
        torch.testing.assert_close(loaded.model(images, goal), model(images, goal))
    other = {k: v + 0.01 for k, v in encoder.state_dict().items()}
    torch.save(other, tmp_path / "other.pth")
    with pytest.raises(CheckpointError, match=r"other.pth: DINOv2 weights digest .* differs"):
        load_trav_checkpoint(tmp_path / "ck", backbone_weights=tmp_path / "other.pth")


def test_checkpoint_errors_name_version_and_keys(tmp_path: Path) -> None:
    model = TravModel(small_config(), SmallEncoder(64))
    folder = tmp_path / "ck"
    save_trav_checkpoint(folder, model, backbone_weights=None, meta={}, stats={})
    config = json.loads((folder / "config.json").read_text())
    from safetensors.torch import load_file, save_file

    state = load_file(str(folder / "weights.safetensors"))
    state["head.extra"] = torch.zeros(1)
    del state["head.mlp.0.bias"]
    save_file(state, str(folder / "weights.safetensors"))
    with pytest.raises(
        CheckpointError,
        match=r"missing keys \['head.mlp.0.bias'\]; unexpected keys \['head.extra'\]",
    ):
        load_trav_checkpoint(folder)
    config["format_version"] = 99
    (folder / "config.json").write_text(json.dumps(config))
    with pytest.raises(CheckpointError, match=r"format_version=99, expected 1"):
        load_trav_checkpoint(folder)
    with pytest.raises(CheckpointError, match=r"no config.json"):
        load_trav_checkpoint(tmp_path / "nothing")


def test_dinov2_without_weights_is_a_config_error() -> None:
    from models.trav.network import build_backbone

    with pytest.raises(ConfigError, match=r"needs --weights FILE"):
        build_backbone(TravConfig(), None)


@pytest.mark.slow
def test_bf16_autocast_keeps_tokens_and_decisions() -> None:
    """bf16 tokens differ from fp32 by ~1 % and the trained head decides the same."""
    encoder = DinoV2Encoder().eval()
    with torch.no_grad():
        for i, p in enumerate(encoder.parameters()):
            p.copy_(torch.randn(p.shape, generator=torch.Generator().manual_seed(i)) * 0.05)
    images, _ = batch(2, 3, seed=5)
    fp32 = encode_images(encoder, images, Precision.FP32)
    bf16 = encode_images(encoder, images, Precision.BF16)
    relative = float((bf16 - fp32).norm() / fp32.norm())
    cosine = functional.cosine_similarity(bf16.flatten(0, 1), fp32.flatten(0, 1), dim=1)
    assert relative < 0.05 and float(cosine.min()) > 0.99
    head = TravHead(TravConfig(hidden_dim=32, **PAPER_HEAD)).eval()
    goals = torch.rand((2, 256), generator=torch.Generator().manual_seed(2)) * 3
    with torch.no_grad():
        p32 = torch.softmax(head(fp32, goals), 1)[:, 1]
        p16 = torch.softmax(head(bf16, goals), 1)[:, 1]
    assert float((p32 - p16).abs().max()) < 0.02


class CountingEncoder:
    """A real PatchEncoder that counts the images it encodes (for cache tests)."""

    def __init__(self) -> None:
        self.inner = SmallEncoder(64).eval()
        self.encoded = 0

    @property
    def name(self) -> str:
        return "counting"

    @property
    def embed_dim(self) -> int:
        return 64

    @property
    def version(self) -> str:
        return self.inner.version

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        self.encoded += len(images)
        return self.inner.encode(images)


def test_token_cache_computes_each_image_once(tmp_path: Path) -> None:
    encoder = CountingEncoder()
    assert isinstance(encoder, PatchEncoder)
    rng = np.random.default_rng(0)
    images = {f"{i:064x}": rng.integers(0, 255, (224, 224, 3), dtype=np.uint8) for i in range(5)}
    cache = FeatureCache(tmp_path, tokens_namespace(encoder))
    first = cached_tokens(
        encoder, cache, list(images), images.__getitem__, precision=Precision.FP32, batch_size=2
    )
    again = cached_tokens(
        encoder, cache, list(images)[::-1], images.__getitem__, precision=Precision.FP32
    )
    assert encoder.encoded == 5
    assert first.dtype == torch.float16 and first.shape == (5, 256, 64)
    assert torch.equal(again, first.flip(0))
    stored = np.load(cache.path(next(iter(images))))
    assert stored.dtype == np.float16
    direct = encode_images(
        encoder,
        torch.from_numpy(images[next(iter(images))]).permute(2, 0, 1)[None].float() / 255,
        Precision.FP32,
    )
    torch.testing.assert_close(first[0].float(), direct[0], atol=2e-3, rtol=2e-3)


@pytest.mark.parametrize("pooling", [False, True])
def test_reduced_cache_scores_like_the_full_model(tmp_path: Path, pooling: bool) -> None:
    config = replace(small_config(), has_goal_pooling=pooling, has_flat_features=not pooling)
    model = TravModel(config, SmallEncoder(64)).eval()
    predictor = TravPredictor(model, cache_root=tmp_path, precision=Precision.FP32)
    rng = np.random.default_rng(1)
    images = {f"{i:064x}": rng.integers(0, 255, (224, 224, 3), dtype=np.uint8) for i in range(3)}
    shas = list(images)
    reduced = predictor.reduced_features(shas, images.__getitem__)
    assert reduced.shape == (3, 2560)
    assert len(list((tmp_path / f"reduced-{predictor.digest}").rglob("*.npy"))) == 3
    pairs = torch.tensor([0, 0, 1, 2, 2, 2])
    goal = torch.rand((6, 256), generator=torch.Generator().manual_seed(0)) * 3
    fast = predictor.score_pairs(reduced, pairs, goal)
    stacked = torch.from_numpy(np.stack([images[shas[i]] for i in pairs.tolist()]))
    slow = predictor.predict(stacked.permute(0, 3, 1, 2).float() / 255, goal)
    torch.testing.assert_close(fast, slow, atol=5e-3, rtol=0)


def _pair_model(pooling: bool, *, has_target_kind: bool = False) -> TravModel:
    torch.manual_seed(0)
    config = TravConfig(
        backbone=BackboneKind.SMALL,
        embed_dim=64,
        hidden_dim=64,
        freeze_backbone=True,
        has_goal_pooling=pooling,
        has_flat_features=True,
        has_target_kind=has_target_kind,
    )
    return TravModel(config, SmallEncoder(64)).eval()


def _plain_scores(
    model: TravModel, reduced: torch.Tensor, pairs: torch.Tensor, goal: torch.Tensor
) -> torch.Tensor:
    """Probabilities of the head on each pair's own features, no pair-scoring shortcut."""
    with torch.no_grad():
        return torch.softmax(model.head.classify(reduced[pairs], goal), 1)[:, 1]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("pooling", "has_target_kind"), [(False, False), (True, False), (True, True)]
)
def test_one_hot_goals_score_like_the_plain_head(pooling: bool, has_target_kind: bool) -> None:
    # Patch-depth goals are one-hot: score_pairs takes one weight row per pair for them (and
    # one for the target kind).
    model = _pair_model(pooling, has_target_kind=has_target_kind)
    g = torch.Generator().manual_seed(4)
    reduced = torch.randn((4, 2560), generator=g)
    pairs = torch.randint(0, 4, (5_000,), generator=g)
    depth = torch.rand(5_000, generator=g) * 3 + 0.1
    pixel = torch.rand((5_000, 2), generator=g) * torch.tensor([640.0, 480.0])
    kind = torch.rand(5_000, generator=g) < 0.3 if has_target_kind else None
    goal = encode_goal(
        torch.stack([torch.zeros(5_000), torch.zeros(5_000), depth], 1),
        pixel,
        torch.tensor([[640.0, 480.0]]).expand(5_000, 2),
        GoalEncoding.PATCH_DEPTH,
        kind,
    )
    assert goal.shape == (5_000, model.config.goal_dim)
    fast = TravPredictor(model, precision=Precision.FP32).score_pairs(reduced, pairs, goal)
    plain = _plain_scores(model, reduced, pairs, goal)
    torch.testing.assert_close(fast, plain, atol=1e-5, rtol=0)
    if kind is not None:  # the target kind is an input the scores depend on
        flipped = torch.cat([goal[:, :256], 1.0 - goal[:, 256:]], dim=1)
        assert float((_plain_scores(model, reduced, pairs, flipped) - plain).abs().max()) > 1e-5


@pytest.mark.slow
@pytest.mark.parametrize("pooling", [False, True])
def test_bf16_pair_scoring_matches_fp32(pooling: bool) -> None:
    model = _pair_model(pooling)
    g = torch.Generator().manual_seed(3)
    reduced = torch.randn((4, 2560), generator=g)
    pairs = torch.randint(0, 4, (40_000,), generator=g)
    goal = torch.rand((40_000, 256), generator=g) * 3
    fp32 = TravPredictor(model, precision=Precision.FP32).score_pairs(reduced, pairs, goal)
    bf16 = TravPredictor(model, precision=Precision.BF16).score_pairs(reduced, pairs, goal)
    plain = _plain_scores(model, reduced, pairs, goal)
    torch.testing.assert_close(fp32, plain, atol=1e-5, rtol=0)
    assert float((bf16 - fp32).abs().max()) < 0.01
    clear = (fp32 - 0.5).abs() > 0.01
    assert torch.equal((bf16 >= 0.5)[clear], (fp32 >= 0.5)[clear])


def test_head_reduces_each_image_once_with_the_same_logits() -> None:
    head = TravHead(small_config()).eval()
    g = torch.Generator().manual_seed(2)
    tokens = torch.randn((3, 256, 64), generator=g)
    goal = torch.rand((7, 256), generator=g)
    image_of = torch.tensor([0, 0, 2, 1, 2, 2, 0])
    with torch.no_grad():
        grouped = head(tokens, goal, image_of)
        per_sample = head(tokens[image_of], goal)
    torch.testing.assert_close(grouped, per_sample, atol=1e-5, rtol=1e-5)
