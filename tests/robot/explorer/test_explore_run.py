from __future__ import annotations

import json
from pathlib import Path

import pytest

from robot.explore_run import plan_threshold_of
from topomap.errors import ConfigError


def test_plan_threshold_is_a_probability_or_the_models_own(tmp_path: Path) -> None:
    model = tmp_path / "trav"
    model.mkdir()
    (model / "stats.json").write_text(json.dumps({"threshold": 0.62}))
    assert plan_threshold_of("model", model) == 0.62
    assert plan_threshold_of(0.7, None) == 0.7
    with pytest.raises(ConfigError, match=r"needs a Trav_θ checkpoint, not the oracle"):
        plan_threshold_of("model", None)
    (model / "stats.json").write_text(json.dumps({"threshold": 1.5}))
    with pytest.raises(ConfigError, match=r"stats.json: no validation 'threshold' in \(0, 1\)"):
        plan_threshold_of("model", model)
