"""DINOv2 ViT-S/14 in the official parameter layout, loaded strictly from a local file.

The module tree mirrors ``facebookresearch/dinov2``'s ``vit_small(patch_size=14)`` so that the
official ``dinov2_vits14_pretrain.pth`` loads with no renaming. A Hugging Face
``facebook/dinov2-small`` folder (``config.json`` + ``model.safetensors`` or
``pytorch_model.bin``) is converted to that layout first. Nothing is downloaded: the user names the
file. The 37 x 37 position embeddings of the 518 px pre-training are resized bicubically to the
16 x 16 grid of a 224 px input, as ``transformers``' ``Dinov2Model`` does.
"""

from __future__ import annotations

import json
import logging
import re
from pathlib import Path

import torch
from torch import nn
from torch.nn import functional

from models.backbones.base import PATCH_GRID, normalise_images, weights_digest
from topomap.errors import CheckpointError

logger = logging.getLogger(__name__)

NAME = "dinov2-s14"
EMBED_DIM = 384
DEPTH = 12
NUM_HEADS = 6
MLP_DIM = 1536
PATCH_PX = 14
PRETRAIN_GRID = 37
"""Position-embedding grid of the 518 px pre-training resolution."""
LAYER_NORM_EPS = 1e-6


class _Attention(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.qkv = nn.Linear(EMBED_DIM, 3 * EMBED_DIM)
        self.proj = nn.Linear(EMBED_DIM, EMBED_DIM)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        qkv = self.qkv(x).reshape(b, n, 3, NUM_HEADS, d // NUM_HEADS).permute(2, 0, 3, 1, 4)
        out = functional.scaled_dot_product_attention(qkv[0], qkv[1], qkv[2])  # (B, h, N, d/h)
        projected: torch.Tensor = self.proj(out.transpose(1, 2).reshape(b, n, d))
        return projected


class _Mlp(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.fc1 = nn.Linear(EMBED_DIM, MLP_DIM)
        self.fc2 = nn.Linear(MLP_DIM, EMBED_DIM)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.fc2(functional.gelu(self.fc1(x)))
        return out


class _LayerScale(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.gamma = nn.Parameter(torch.full((EMBED_DIM,), 1e-5))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.gamma


class _Block(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(EMBED_DIM, eps=LAYER_NORM_EPS)
        self.attn = _Attention()
        self.ls1 = _LayerScale()
        self.norm2 = nn.LayerNorm(EMBED_DIM, eps=LAYER_NORM_EPS)
        self.mlp = _Mlp()
        self.ls2 = _LayerScale()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.ls1(self.attn(self.norm1(x)))
        out: torch.Tensor = x + self.ls2(self.mlp(self.norm2(x)))
        return out


class _PatchEmbed(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.proj = nn.Conv2d(3, EMBED_DIM, kernel_size=PATCH_PX, stride=PATCH_PX)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.proj(x)
        return out.flatten(2).transpose(1, 2)  # (B, N, D)


class DinoV2Encoder(nn.Module):
    """ViT-S/14 returning the final-norm patch tokens (``x_norm_patchtokens``).

    Shapes: images (B, 3, 224, 224) -> patch embedding (B, 256, 384) -> prepend CLS (B, 257, 384)
    -> 12 blocks -> LayerNorm -> drop CLS -> (B, 256, 384).
    """

    def __init__(self) -> None:
        super().__init__()
        self.cls_token = nn.Parameter(torch.zeros(1, 1, EMBED_DIM))
        self.pos_embed = nn.Parameter(torch.zeros(1, 1 + PRETRAIN_GRID**2, EMBED_DIM))
        self.mask_token = nn.Parameter(torch.zeros(1, EMBED_DIM))
        self.patch_embed = _PatchEmbed()
        self.blocks = nn.ModuleList(_Block() for _ in range(DEPTH))
        self.norm = nn.LayerNorm(EMBED_DIM, eps=LAYER_NORM_EPS)
        self._digest: str | None = None

    @property
    def name(self) -> str:
        """Registry name."""
        return NAME

    @property
    def embed_dim(self) -> int:
        """Token width (384)."""
        return EMBED_DIM

    @property
    def version(self) -> str:
        """Digest of the loaded weights."""
        if self._digest is None:
            self._digest = weights_digest(self)
        return self._digest

    def _position_embedding(self, grid_h: int, grid_w: int) -> torch.Tensor:
        cls_pos = self.pos_embed[:, :1]
        patch_pos = self.pos_embed[:, 1:].reshape(1, PRETRAIN_GRID, PRETRAIN_GRID, EMBED_DIM)
        if (grid_h, grid_w) != (PRETRAIN_GRID, PRETRAIN_GRID):
            resized = functional.interpolate(
                patch_pos.permute(0, 3, 1, 2).to(torch.float32),
                size=(grid_h, grid_w),
                mode="bicubic",
                align_corners=False,
            )
            patch_pos = resized.to(self.pos_embed.dtype).permute(0, 2, 3, 1)
        return torch.cat([cls_pos, patch_pos.reshape(1, grid_h * grid_w, EMBED_DIM)], dim=1)

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        """Patch tokens of ImageNet-normalised pixels (B, 3, H, W) -> (B, H/14 * W/14, 384)."""
        b, _, h, w = pixels.shape
        x: torch.Tensor = self.patch_embed(pixels)
        x = torch.cat([self.cls_token.expand(b, -1, -1), x], dim=1)
        x = x + self._position_embedding(h // PATCH_PX, w // PATCH_PX)
        for block in self.blocks:
            x = block(x)
        normed: torch.Tensor = self.norm(x)
        return normed[:, 1:]

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, 224, 224) RGB in [0, 1] -> (B, 256, 384)."""
        tokens: torch.Tensor = self(normalise_images(images))
        assert tokens.shape[1] == PATCH_GRID * PATCH_GRID, tokens.shape
        return tokens


_HF_RENAMES: tuple[tuple[str, str], ...] = (
    (r"^embeddings\.cls_token$", "cls_token"),
    (r"^embeddings\.mask_token$", "mask_token"),
    (r"^embeddings\.position_embeddings$", "pos_embed"),
    (r"^embeddings\.patch_embeddings\.projection\.", "patch_embed.proj."),
    (r"^encoder\.layer\.(\d+)\.attention\.output\.dense\.", r"blocks.\1.attn.proj."),
    (r"^encoder\.layer\.(\d+)\.attention\.o_proj\.", r"blocks.\1.attn.proj."),
    (r"^encoder\.layer\.(\d+)\.layer_scale1\.lambda1$", r"blocks.\1.ls1.gamma"),
    (r"^encoder\.layer\.(\d+)\.layer_scale2\.lambda1$", r"blocks.\1.ls2.gamma"),
    (r"^encoder\.layer\.(\d+)\.(norm1|norm2|mlp\.fc1|mlp\.fc2)\.", r"blocks.\1.\2."),
    (r"^layernorm\.", "norm."),
)
_HF_QKV = re.compile(
    r"^encoder\.layer\.(\d+)\.attention\.(?:attention\.(query|key|value)|(q_proj|k_proj|v_proj))"
    r"\.(weight|bias)$"
)
_QKV_ORDER = {"query": 0, "key": 1, "value": 2, "q_proj": 0, "k_proj": 1, "v_proj": 2}


def official_from_hf(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Rename a Hugging Face ``Dinov2Model`` state dict to the official layout.

    Accepts both the ``attention.attention.query`` names of transformers 4 and the
    ``attention.q_proj`` names of transformers 5; separate q, k, v projections are stacked into
    one ``qkv``. Keys that match no rule are kept, so a strict load reports them.
    """
    out: dict[str, torch.Tensor] = {}
    qkv: dict[tuple[int, str], dict[int, torch.Tensor]] = {}
    for key, tensor in state.items():
        match = _HF_QKV.match(key)
        if match:
            which = match.group(2) or match.group(3)
            qkv.setdefault((int(match.group(1)), match.group(4)), {})[_QKV_ORDER[which]] = tensor
            continue
        new = key
        for pattern, replacement in _HF_RENAMES:
            new, count = re.subn(pattern, replacement, key)
            if count:
                break
        out[new] = tensor
    for (layer, param), parts in qkv.items():
        if sorted(parts) != [0, 1, 2]:
            for index, tensor in parts.items():
                out[f"encoder.layer.{layer}.attention.part{index}.{param}"] = tensor
            continue
        out[f"blocks.{layer}.attn.qkv.{param}"] = torch.cat([parts[0], parts[1], parts[2]], dim=0)
    return out


def _read_hf_folder(folder: Path) -> dict[str, torch.Tensor]:
    config_path = folder / "config.json"
    if not config_path.is_file():
        raise CheckpointError(f"{folder}: not a Hugging Face model folder (no config.json)")
    config = json.loads(config_path.read_text())
    expected = {"hidden_size": EMBED_DIM, "num_hidden_layers": DEPTH, "patch_size": PATCH_PX,
                "num_attention_heads": NUM_HEADS}  # fmt: skip
    for field, want in expected.items():
        if config.get(field) != want:
            raise CheckpointError(
                f"{config_path}: {field}={config.get(field)!r}, expected {want} for ViT-S/14"
            )
    safetensors_path = folder / "model.safetensors"
    bin_path = folder / "pytorch_model.bin"
    if safetensors_path.is_file():
        from safetensors.torch import load_file

        return official_from_hf(load_file(str(safetensors_path)))
    if bin_path.is_file():
        return official_from_hf(torch.load(bin_path, map_location="cpu", weights_only=True))
    raise CheckpointError(f"{folder}: has neither model.safetensors nor pytorch_model.bin")


def read_dinov2_state(path: Path) -> dict[str, torch.Tensor]:
    """The official-layout state dict in a local file or Hugging Face folder.

    Args:
        path: ``dinov2_vits14_pretrain.pth`` (or any ``.pth``/``.pt``/``.safetensors`` in the
            official layout) or a ``facebook/dinov2-small`` folder.

    Raises:
        CheckpointError: the path is missing, unreadable or of another architecture.
    """
    if path.is_dir():
        return _read_hf_folder(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such DINOv2 weights file or folder")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        return load_file(str(path))
    try:
        loaded = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, OSError, ValueError) as err:
        raise CheckpointError(f"{path}: cannot read as a torch state dict: {err}") from err
    if not isinstance(loaded, dict):
        raise CheckpointError(f"{path}: holds a {type(loaded).__name__}, not a state dict")
    return {str(k): v for k, v in loaded.items()}


def load_state_strictly(module: nn.Module, state: dict[str, torch.Tensor], source: Path) -> None:
    """``load_state_dict(strict=True)`` whose error names the file and lists the bad keys.

    Raises:
        CheckpointError: keys are missing or unexpected, or a shape differs.
    """
    own = module.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    if missing or unexpected:
        raise CheckpointError(
            f"{source}: weights do not match {type(module).__name__}: "
            f"missing keys {missing}; unexpected keys {unexpected}"
        )
    wrong = [
        f"{k}: {tuple(state[k].shape)} != {tuple(v.shape)}"
        for k, v in own.items()
        if tuple(state[k].shape) != tuple(v.shape)
    ]
    if wrong:
        raise CheckpointError(f"{source}: shape mismatch (file != model): {wrong}")
    module.load_state_dict(state, strict=True)


def load_dinov2(path: Path) -> DinoV2Encoder:
    """A ViT-S/14 with the weights in ``path`` (file or Hugging Face folder), in eval mode.

    Raises:
        CheckpointError: see :func:`read_dinov2_state` and :func:`load_state_strictly`.
    """
    encoder = DinoV2Encoder()
    load_state_strictly(encoder, read_dinov2_state(path), path)
    encoder.eval()
    logger.info("loaded DINOv2 ViT-S/14 from %s (version %s)", path, encoder.version)
    return encoder
