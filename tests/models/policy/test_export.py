"""ONNX and TorchScript exports compute what the torch policy computes."""

from __future__ import annotations

from pathlib import Path

import pytest
from bc_factories import tiny_config

from models.policy.export import check_export, export_policy
from models.policy.network import build_backbone
from models.policy.policy import BCPolicy
from topomap.errors import ConfigError


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["onnx", "torchscript"])
def test_export_equals_torch(tmp_path: Path, fmt: str) -> None:
    cfg = tiny_config()
    policy = BCPolicy(cfg, build_backbone(cfg)).eval()
    result = export_policy(policy, tmp_path / fmt, fmt)
    assert all(f.is_file() for f in result.files)
    assert result.max_abs_error < 1e-4
    assert check_export(policy, tmp_path / fmt, fmt, batch=1) < 1e-4


def test_export_refuses_unknown_format(tmp_path: Path) -> None:
    cfg = tiny_config()
    with pytest.raises(ConfigError, match=r"export format 'tensorrt'; choose one of"):
        export_policy(BCPolicy(cfg, build_backbone(cfg)), tmp_path, "tensorrt")
