"""The explorer warns when it loads a Trav_θ whose training judged it not fit to drive."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import pytest

from robot.explore_run import report_models, warn_if_unfit


def _checkpoint(root: Path, is_fit: bool) -> Path:
    folder = root / ("fit" if is_fit else "unfit")
    folder.mkdir()
    reasons = [] if is_fit else ["validation AUC 0.520 < 0.8: it ranks untraversable edges"]
    (folder / "stats.json").write_text(
        json.dumps({"fitness": {"is_fit": is_fit, "reasons": reasons}})
    )
    return folder


def test_loading_an_unfit_model_warns_and_the_report_says_so(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    unfit = _checkpoint(tmp_path, is_fit=False)
    with caplog.at_level(logging.WARNING, logger="robot.explore_run"):
        warn_if_unfit(unfit)
    assert "NOT FIT TO DRIVE" in caplog.text and "AUC 0.520" in caplog.text
    models = report_models(unfit, None)
    assert models["trav"] == str(unfit) and models["bc"] == "oracle"
    assert "NOT FIT TO DRIVE" in models["trav_fitness"]


def test_a_fit_model_or_the_oracle_loads_without_warning(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    fit = _checkpoint(tmp_path, is_fit=True)
    with caplog.at_level(logging.WARNING, logger="robot.explore_run"):
        warn_if_unfit(fit)
        warn_if_unfit(tmp_path)  # an older checkpoint without stats.json
    assert caplog.text == ""
    assert report_models(fit, fit) == {"trav": str(fit), "bc": str(fit)}
    assert report_models(None, None) == {"trav": "oracle", "bc": "oracle"}
