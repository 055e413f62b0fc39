"""DINOv2 ViT-S/14 loading: official layout and HF folders against transformers' Dinov2Model."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from safetensors.torch import save_file
from transformers import Dinov2Config, Dinov2Model

from models.backbones.base import normalise_images
from models.backbones.dinov2 import load_dinov2, official_from_hf
from topomap.errors import CheckpointError


def _hf_model(seed: int = 0) -> Dinov2Model:
    config = Dinov2Config(
        hidden_size=384,
        num_hidden_layers=12,
        num_attention_heads=6,
        mlp_ratio=4,
        patch_size=14,
        image_size=518,
        layerscale_value=1.0,
    )
    config._attn_implementation = "eager"  # softmax(QK^T)V written out, unlike our SDPA
    model = Dinov2Model(config)
    model.train(False)
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.parameters():  # random everywhere, layer scales and norms included
            p.copy_(torch.randn(p.shape, generator=generator) * 0.05 + (p == 1).float())
    return model


@pytest.fixture(scope="module")
def hf() -> Dinov2Model:
    """One random transformers model for the module (tests only read it)."""
    return _hf_model()


def _images(seed: int = 1) -> torch.Tensor:
    return torch.rand((2, 3, 224, 224), generator=torch.Generator().manual_seed(seed))


def _reference_tokens(model: Dinov2Model, images: torch.Tensor) -> torch.Tensor:
    with torch.no_grad():
        out: torch.Tensor = model(pixel_values=normalise_images(images)).last_hidden_state
    return out[:, 1:]


def _v4_names(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """transformers-4 key names (the layout of the facebook/dinov2-small hub folder)."""
    renames = {
        ".attention.q_proj.": ".attention.attention.query.",
        ".attention.k_proj.": ".attention.attention.key.",
        ".attention.v_proj.": ".attention.attention.value.",
        ".attention.o_proj.": ".attention.output.dense.",
    }
    out = {}
    for key, value in state.items():
        renamed = key
        for old, new in renames.items():
            renamed = renamed.replace(old, new)
        out[renamed] = value.contiguous()
    return out


@pytest.mark.slow
def test_official_checkpoint_gives_the_outputs_of_transformers(
    tmp_path: Path, hf: Dinov2Model
) -> None:
    official = official_from_hf(hf.state_dict())
    assert "blocks.11.attn.qkv.weight" in official and "pos_embed" in official
    path = tmp_path / "dinov2_vits14_pretrain.pth"
    torch.save(official, path)
    encoder = load_dinov2(path)
    images = _images()
    with torch.no_grad():
        ours = encoder.encode(images)
    assert ours.shape == (2, 256, 384)
    torch.testing.assert_close(ours, _reference_tokens(hf, images), atol=2e-5, rtol=1e-4)


@pytest.mark.slow
@pytest.mark.parametrize("naming", ["v4", "v5"])
def test_hugging_face_folder_loads_to_the_same_outputs(
    tmp_path: Path, naming: str, hf: Dinov2Model
) -> None:
    state = {k: v.contiguous() for k, v in hf.state_dict().items()}
    if naming == "v4":
        state = _v4_names(state)
    folder = tmp_path / "dinov2-small"
    folder.mkdir()
    save_file(state, str(folder / "model.safetensors"))
    (folder / "config.json").write_text(hf.config.to_json_string())
    encoder = load_dinov2(folder)
    images = _images(2)
    with torch.no_grad():
        ours = encoder.encode(images)
    torch.testing.assert_close(ours, _reference_tokens(hf, images), atol=2e-5, rtol=1e-4)


@pytest.mark.slow
def test_strict_load_lists_missing_and_unexpected_keys(tmp_path: Path, hf: Dinov2Model) -> None:
    official = official_from_hf(hf.state_dict())
    del official["blocks.3.ls1.gamma"]
    official["head.weight"] = torch.zeros(3)
    path = tmp_path / "broken.pth"
    torch.save(official, path)
    with pytest.raises(
        CheckpointError,
        match=r"broken.pth.*missing keys \['blocks.3.ls1.gamma'\].*"
        r"unexpected keys \['head.weight'\]",
    ):
        load_dinov2(path)


def test_hugging_face_folder_of_another_size_is_refused(tmp_path: Path) -> None:
    (tmp_path / "config.json").write_text(json.dumps({"hidden_size": 768, "patch_size": 14}))
    with pytest.raises(CheckpointError, match=r"hidden_size=768, expected 384"):
        load_dinov2(tmp_path)


def test_missing_weights_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match=r"nope.pth: no such DINOv2 weights"):
        load_dinov2(tmp_path / "nope.pth")
