"""Export of π_θ for the robot: ONNX or TorchScript, as the two graphs the runtime calls.

The runtime encodes each frame once and fuses a window of codes, so the export writes
``encoder.{onnx,pt}`` ((N, 3, S, S) uint8 -> (N, D) codes) and ``fusion.{onnx,pt}`` (codes and
low-dimensional inputs -> (B, ℓ, 2) chunk), plus ``export.json`` naming the inputs and the
checkpoint. :func:`check_export` runs both against the torch policy.
"""

from __future__ import annotations

import json
import logging
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
import numpy.typing as npt
import torch
from torch import nn

from models.policy.policy import BCPolicy
from topomap.errors import ConfigError

logger = logging.getLogger(__name__)

FORMATS = ("onnx", "torchscript")
FUSION_INPUTS = (
    "codes", "delta_poses", "past_actions", "obs_is_pad", "past_action_is_pad", "goal_robot",
)  # fmt: skip


class _Fusion(nn.Module):
    def __init__(self, policy: BCPolicy) -> None:
        super().__init__()
        self.network = policy.network

    def forward(
        self, codes: torch.Tensor, delta_poses: torch.Tensor, past_actions: torch.Tensor,
        obs_is_pad: torch.Tensor, past_action_is_pad: torch.Tensor, goal_robot: torch.Tensor,
    ) -> torch.Tensor:  # fmt: skip
        return self.network.fuse(
            codes, delta_poses, past_actions, obs_is_pad, past_action_is_pad, goal_robot
        )


class _Encoder(nn.Module):
    def __init__(self, policy: BCPolicy) -> None:
        super().__init__()
        self.network = policy.network

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.network.encode_images(images)


@dataclass(frozen=True, slots=True)
class ExportResult:
    """Files written and how far they are from the torch policy."""

    folder: Path
    format: str
    files: tuple[Path, ...]
    max_abs_error: float
    """Largest |exported - torch| over the check inputs (chunk actions, m/s or rad/s)."""


def example_inputs(
    policy: BCPolicy, batch: int = 2, seed: int = 0
) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
    """Random images (B M, 3, S, S) uint8 and fusion inputs for a batch of ``batch`` windows."""
    cfg = policy.config
    g = torch.Generator().manual_seed(seed)
    h, m, s = cfg.history_len, cfg.num_cameras, cfg.image_size_px
    images = torch.randint(0, 256, (batch * m, 3, s, s), dtype=torch.uint8, generator=g)
    with torch.no_grad():
        codes = policy.network.encode_images(images).reshape(batch, 1, m, -1).repeat(1, h, 1, 1)
    obs_pad = torch.zeros(batch, h, dtype=torch.bool)
    obs_pad[0, 0] = True
    lowdim = (
        codes,
        torch.randn(batch, h, 12, generator=g) * 0.1,
        torch.rand(batch, h - 1, 2, generator=g),
        obs_pad,
        torch.zeros(batch, h - 1, dtype=torch.bool),
        torch.randn(batch, 3, generator=g) * 3.0,
    )
    return images, lowdim


def export_policy(policy: BCPolicy, folder: Path, fmt: str) -> ExportResult:
    """Write the encoder and fusion graphs of ``policy`` in ``fmt`` and check them.

    Raises:
        ConfigError: an unknown format.
    """
    if fmt not in FORMATS:
        raise ConfigError(f"export format {fmt!r}; choose one of {FORMATS}")
    policy = policy.eval()
    folder.mkdir(parents=True, exist_ok=True)
    images, lowdim = example_inputs(policy)
    encoder, fusion = _Encoder(policy).eval(), _Fusion(policy).eval()
    if fmt == "onnx":
        files = (folder / "encoder.onnx", folder / "fusion.onnx")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.onnx.export(
                encoder, (images,), str(files[0]), dynamo=False, input_names=["images"],
                output_names=["codes"], dynamic_axes={"images": {0: "n"}, "codes": {0: "n"}},
            )  # fmt: skip
            torch.onnx.export(
                fusion, lowdim, str(files[1]), dynamo=False, input_names=list(FUSION_INPUTS),
                output_names=["actions"],
                dynamic_axes={name: {0: "batch"} for name in (*FUSION_INPUTS, "actions")},
            )  # fmt: skip
    else:
        files = (folder / "encoder.pt", folder / "fusion.pt")
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # TorchScript still works in 2.13
            torch.jit.trace(encoder, (images,)).save(str(files[0]))  # type: ignore[no-untyped-call]  # torch.jit has no annotations
            torch.jit.trace(fusion, lowdim).save(str(files[1]))  # type: ignore[no-untyped-call]
    (folder / "export.json").write_text(
        json.dumps(
            {
                "format": fmt,
                "config": policy.config.to_dict(),
                "fusion_inputs": FUSION_INPUTS,
                "files": [f.name for f in files],
            },
            indent=2,
        )
    )
    error = check_export(policy, folder, fmt)
    logger.info("exported %s to %s (max abs error %.2e)", fmt, folder, error)
    return ExportResult(folder, fmt, files, error)


def run_exported(
    folder: Path, fmt: str, images: torch.Tensor, lowdim: tuple[torch.Tensor, ...]
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """Codes and chunk computed by the exported graphs in ``folder``."""
    if fmt == "onnx":
        import onnxruntime as ort  # type: ignore[import-untyped]  # no stubs

        enc = ort.InferenceSession(str(folder / "encoder.onnx"))
        fus = ort.InferenceSession(str(folder / "fusion.onnx"))
        codes = enc.run(None, {"images": images.numpy()})[0]
        feeds = {name: t.numpy() for name, t in zip(FUSION_INPUTS, lowdim, strict=True)}
        return codes, fus.run(None, feeds)[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        enc_ts = torch.jit.load(str(folder / "encoder.pt"))  # type: ignore[no-untyped-call]
        fus_ts = torch.jit.load(str(folder / "fusion.pt"))  # type: ignore[no-untyped-call]
    with torch.no_grad():
        return (
            cast(torch.Tensor, enc_ts(images)).numpy(),
            cast(torch.Tensor, fus_ts(*lowdim)).numpy(),
        )


def check_export(policy: BCPolicy, folder: Path, fmt: str, batch: int = 3) -> float:
    """Largest |exported - torch| of codes and chunks on fresh inputs of another batch size."""
    images, lowdim = example_inputs(policy, batch=batch, seed=1)
    codes, chunk = run_exported(folder, fmt, images, lowdim)
    with torch.no_grad():
        want_codes = policy.network.encode_images(images).numpy()
        want_chunk = policy.network.fuse(*lowdim).numpy()
    return float(max(np.abs(codes - want_codes).max(), np.abs(chunk - want_chunk).max()))
