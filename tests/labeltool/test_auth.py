"""labeltool.auth: the token policy and gate."""

from __future__ import annotations

import pytest

from labeltool.auth import TokenGate, check_token_policy
from topomap.errors import ConfigError


def test_token_required_off_loopback() -> None:
    check_token_policy("127.0.0.1", None)
    with pytest.raises(ConfigError, match=r"--host '0.0.0.0' is reachable .* --token is required"):
        check_token_policy("0.0.0.0", None)
    gate = TokenGate("s3cret-token")
    assert gate.accepts("s3cret-token") and not gate.accepts("s3cret-tokeN")
