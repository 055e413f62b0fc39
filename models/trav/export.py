"""Trav_θ for the robot: ONNX (TensorRT on a Jetson) or TorchScript, checked against torch.

Both use torch's tracing exporters (``torch.onnx.export(dynamo=False)`` and ``torch.jit.trace``),
which torch 2.13 marks deprecated; their graphs are checked numerically on every export.

The exported graph takes ``images`` (B, 3, 224, 224) RGB in [0, 1] and ``goal`` (B, W), the
encoded goal of :func:`models.trav.network.encode_goal`, and returns ``probability`` (B,) that
the goal is traversable. A JSON file beside it records the goal encoding and the checkpoint.
"""

from __future__ import annotations

import json
import logging
import warnings
from enum import Enum
from pathlib import Path

import numpy as np
import torch
from torch import nn

from models.trav.checkpoint import load_trav_checkpoint
from models.trav.network import TRAVERSABLE_CLASS, TravModel
from topomap.errors import CheckpointError

logger = logging.getLogger(__name__)

OPSET = 17


class ExportFormat(Enum):
    """Formats :func:`export_trav` writes."""

    ONNX = "onnx"
    TORCHSCRIPT = "torchscript"


class TravProbability(nn.Module):
    """The whole Trav_θ as one graph: images and encoded goals -> probability traversable."""

    def __init__(self, model: TravModel) -> None:
        super().__init__()
        self.model = model

    def forward(self, images: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """(B, 3, 224, 224), (B, W) -> (B,)."""
        logits = self.model.head(self.model.backbone.encode(images), goal)
        return torch.softmax(logits, dim=1)[:, TRAVERSABLE_CLASS]


def _example(model: TravModel, batch: int) -> tuple[torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(0)
    images = torch.rand((batch, 3, 224, 224), generator=generator)
    goal = torch.rand((batch, model.config.goal_dim), generator=generator) * 3.0
    return images, goal


def export_model(model: TravModel, out: Path, fmt: ExportFormat) -> Path:
    """Write ``model`` to ``out`` in ``fmt`` and check it against torch on a random batch.

    Returns:
        ``out``.

    Raises:
        CheckpointError: the exported graph's output differs from torch by more than 1e-4.
    """
    wrapped = TravProbability(model.eval()).eval()
    images, goal = _example(model, 2)
    out.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", torch.jit.TracerWarning)  # type: ignore[attr-defined]  # not re-exported in stubs
        # The legacy TorchScript-based exporters are deprecated in favour of torch.export; the
        # new ONNX exporter needs onnxscript, and TensorRT takes either graph.
        warnings.simplefilter("ignore", DeprecationWarning)
        if fmt is ExportFormat.ONNX:
            torch.onnx.export(
                wrapped,
                (images, goal),
                str(out),
                dynamo=False,
                opset_version=OPSET,
                input_names=["images", "goal"],
                output_names=["probability"],
                dynamic_axes={
                    "images": {0: "batch"},
                    "goal": {0: "batch"},
                    "probability": {0: "batch"},
                },
            )
        else:
            traced = torch.jit.trace(wrapped, (images, goal))  # type: ignore[no-untyped-call]  # torch stub
            traced.save(str(out))
    check_export(wrapped, out, fmt)
    (out.parent / f"{out.name}.json").write_text(
        json.dumps(
            {
                "format": fmt.value,
                "inputs": {
                    "images": "(B, 3, 224, 224) float32 RGB in [0, 1]",
                    "goal": f"(B, {model.config.goal_dim}) float32, encoding "
                    f"{model.config.goal_encoding.value!r}"
                    + (", then 1.0 for a frontier target" if model.config.has_target_kind else ""),
                },
                "output": "probability (B,) that the goal is traversable",
                "trav": model.config.to_dict(),
            },
            indent=2,
        )
    )
    logger.info("exported Trav_θ as %s to %s", fmt.value, out)
    return out


def run_exported(
    path: Path, fmt: ExportFormat, images: torch.Tensor, goal: torch.Tensor
) -> np.ndarray:
    """Run an exported file on a batch; returns (B,) probabilities.

    Args:
        path: The exported file.
        fmt: Its format.
        images: (B, 3, 224, 224) RGB in [0, 1].
        goal: (B, W) encoded goals.
    """
    if fmt is ExportFormat.ONNX:
        import onnxruntime  # type: ignore[import-untyped]  # no stubs

        session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        (out,) = session.run(None, {"images": images.numpy(), "goal": goal.numpy()})
        return np.asarray(out)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit.load is deprecated
        loaded = torch.jit.load(str(path))  # type: ignore[no-untyped-call]  # torch stub
    with torch.no_grad():
        return np.asarray(loaded(images, goal).numpy())


def check_export(wrapped: TravProbability, path: Path, fmt: ExportFormat) -> float:
    """Largest |exported - torch| on a batch of 3 (another batch size than traced with).

    Raises:
        CheckpointError: above 1e-4.
    """
    images, goal = _example(wrapped.model, 3)
    with torch.no_grad():
        expected = wrapped(images, goal).numpy()
    got = run_exported(path, fmt, images, goal)
    error = float(np.max(np.abs(got - expected)))
    if not error <= 1e-4:
        raise CheckpointError(f"{path}: exported {fmt.value} differs from torch by {error:.2e}")
    return error


def export_trav(
    checkpoint: Path, out: Path, fmt: ExportFormat, *, backbone_weights: Path | None = None
) -> Path:
    """Export a checkpoint folder (see :func:`export_model`)."""
    loaded = load_trav_checkpoint(checkpoint, backbone_weights=backbone_weights)
    return export_model(loaded.model, out, fmt)
