"""labeltool.app: the app's configuration."""

from __future__ import annotations

import pytest

from labeltool.app import AppConfig
from topomap.errors import ConfigError


def test_app_config_needs_token_off_loopback_and_a_real_annotator() -> None:
    with pytest.raises(ConfigError, match="--token is required"):
        AppConfig(host="0.0.0.0")
    with pytest.raises(ConfigError, match="reserved for the simulator's ground truth"):
        AppConfig(annotator="oracle")
    AppConfig(host="0.0.0.0", token="long-enough-token")
