"""The patch-data folder format shared by its writer (``topomap sim backbone-data``) and readers.

``info.json`` (format version, classes, shards, digest) plus one ``.npz`` shard per site. This
module only reads and checks ``info.json``; it imports neither torch nor the simulator.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from topomap.errors import TopomapError

FORMAT_VERSION = 1
"""Version of the patch-data folder layout."""


class PatchDataError(TopomapError):
    """A patch-data folder that cannot be used."""

    def __init__(self, path: Path, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = path


def read_patch_info(root: Path) -> dict[str, Any]:
    """The ``info.json`` of a patch-data folder, checked.

    Checked: readable, of this format version, and every shard it lists present.

    Raises:
        PatchDataError: missing, unreadable or of another format version; a shard is missing.
    """
    path = root / "info.json"
    try:
        info: Any = json.loads(path.read_text())
    except FileNotFoundError:
        raise PatchDataError(
            path, "no info.json; make one with 'topomap sim backbone-data'"
        ) from None
    except (OSError, json.JSONDecodeError) as err:
        raise PatchDataError(path, f"unreadable: {err}") from err
    if not isinstance(info, dict) or info.get("format_version") != FORMAT_VERSION:
        found = info.get("format_version") if isinstance(info, dict) else None
        raise PatchDataError(path, f"format_version {found!r}; expected {FORMAT_VERSION}")
    for shard in info.get("shards", []):
        if not (root / str(shard["file"])).is_file():
            raise PatchDataError(root / str(shard["file"]), "shard listed in info.json is missing")
    return info
