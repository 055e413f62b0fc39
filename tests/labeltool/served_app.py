"""A labeling app served for a test, and a free port to serve it on."""

from __future__ import annotations

import socket
from dataclasses import dataclass
from pathlib import Path

from labeltool.app import LabelApp
from topomap.store.store import Store


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class LabelTool:
    app: LabelApp
    store: Store
    map_id: int
    db: Path

    @property
    def url(self) -> str:
        return self.app.url
