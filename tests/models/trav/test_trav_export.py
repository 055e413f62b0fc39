"""ONNX and TorchScript exports of Trav_θ give the outputs of torch."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from models.backbones.small import SmallEncoder
from models.trav.checkpoint import save_trav_checkpoint
from models.trav.config import BackboneKind, GoalEncoding, TravConfig
from models.trav.export import ExportFormat, TravProbability, run_exported
from models.trav.inference_cli import export_trav
from models.trav.network import TravModel


def checkpoint(
    folder: Path,
    encoding: GoalEncoding,
    *,
    has_goal_pooling: bool = False,
    has_target_kind: bool = False,
) -> TravModel:
    config = TravConfig(
        backbone=BackboneKind.SMALL,
        embed_dim=64,
        hidden_dim=32,
        goal_encoding=encoding,
        freeze_backbone=False,
        has_goal_pooling=has_goal_pooling,
        has_flat_features=True,
        has_target_kind=has_target_kind,
    )
    model = TravModel(config, SmallEncoder(64, seed=2)).eval()
    save_trav_checkpoint(folder, model, backbone_weights=None, meta={}, stats={})
    return model


@pytest.mark.slow
@pytest.mark.parametrize(
    ("fmt", "encoding", "head"),
    [
        ("onnx", GoalEncoding.PATCH_DEPTH, "plain"),
        ("onnx", GoalEncoding.CAMERA_XYZ, "plain"),
        ("torchscript", GoalEncoding.PATCH_DEPTH, "plain"),
        ("onnx", GoalEncoding.PATCH_DEPTH, "pooling"),
        ("onnx", GoalEncoding.PATCH_DEPTH, "pooling+kind"),  # the default of train trav
        ("torchscript", GoalEncoding.PATCH_DEPTH, "pooling"),
    ],
)
def test_exported_model_equals_torch(
    tmp_path: Path, fmt: str, encoding: GoalEncoding, head: str
) -> None:
    model = checkpoint(
        tmp_path / "ck",
        encoding,
        has_goal_pooling=head.startswith("pooling"),
        has_target_kind=head.endswith("+kind"),
    )
    export_trav(tmp_path / "ck", format=fmt)  # type: ignore[arg-type]
    path = tmp_path / "ck" / ("trav.onnx" if fmt == "onnx" else "trav.pt")
    g = torch.Generator().manual_seed(7)
    images = torch.rand((5, 3, 224, 224), generator=g)
    goal = torch.rand((5, model.config.goal_dim), generator=g) * 3
    with torch.no_grad():
        expected = TravProbability(model)(images, goal).numpy()
    got = run_exported(path, ExportFormat(fmt), images, goal)
    assert got.shape == (5,)
    np.testing.assert_allclose(got, expected, atol=1e-5)
    sidecar = json.loads((path.parent / f"{path.name}.json").read_text())
    assert sidecar["trav"]["goal_encoding"] == encoding.value
