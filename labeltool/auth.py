"""The token gate: nothing from the store reaches a browser before its token is accepted."""

from __future__ import annotations

import hmac
import ipaddress
import logging
import secrets

from topomap.errors import ConfigError

logger = logging.getLogger(__name__)

MIN_TOKEN_CHARS = 8


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or ``localhost``) only accepts connections from this machine."""
    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip()).is_loopback
    except ValueError:
        return False


def check_token_policy(host: str, token: str | None) -> None:
    """A token is required off loopback, and must not be trivially short.

    Raises:
        ConfigError: names the host and what to pass.
    """
    if token is not None and len(token) < MIN_TOKEN_CHARS:
        raise ConfigError(
            f"--token has {len(token)} characters; use at least {MIN_TOKEN_CHARS} "
            f"(e.g. {secrets.token_urlsafe(12)!r})"
        )
    if token is None and not is_loopback(host):
        raise ConfigError(
            f"--host {host!r} is reachable from other machines, so --token is required "
            f"(e.g. --token {secrets.token_urlsafe(12)}); or bind --host 127.0.0.1"
        )


class TokenGate:
    """Compares a client's entered token with the server's, in constant time."""

    def __init__(self, token: str | None) -> None:
        self._token = token

    @property
    def is_required(self) -> bool:
        """Whether clients must enter a token before they see anything."""
        return self._token is not None

    def accepts(self, entered: str) -> bool:
        """Whether ``entered`` is the token (always true when none is required)."""
        if self._token is None:
            return True
        return hmac.compare_digest(entered.strip().encode(), self._token.encode())


__all__ = ["MIN_TOKEN_CHARS", "TokenGate", "check_token_policy", "is_loopback"]
