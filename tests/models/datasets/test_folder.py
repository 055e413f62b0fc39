"""Dataset folders are written whole or not at all: a temporary sibling renamed into place."""

from __future__ import annotations

from pathlib import Path

import pytest

from models.datasets.folder import PARTIAL_SUFFIX, write_folder_atomically
from topomap.errors import ConfigError


def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def _tree(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def test_the_folder_appears_whole_when_the_block_ends(tmp_path: Path) -> None:
    out = tmp_path / "parent" / "ds"
    with write_folder_atomically(out) as partial:
        assert partial.parent == out.parent and partial.name.endswith(PARTIAL_SUFFIX)
        (partial / "images").mkdir()
        (partial / "images" / "a.bin").write_bytes(b"abc")
        (partial / "info.json").write_text("{}")
        assert not out.exists()  # readers see nothing until the rename
    assert _tree(out) == {"images/a.bin": b"abc", "info.json": b"{}"}
    assert _names(out.parent) == ["ds"]


def test_a_failed_block_leaves_no_folder_behind(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    with pytest.raises(ZeroDivisionError), write_folder_atomically(out) as partial:
        (partial / "images").mkdir()
        (partial / "images" / "half.bin").write_bytes(b"x" * 100)
        _ = 1 / 0
    assert _names(tmp_path) == []


def test_an_empty_folder_is_replaced_and_kept_when_the_block_fails(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    out.mkdir()
    with pytest.raises(ValueError, match="disk full"), write_folder_atomically(out) as partial:
        (partial / "info.json").write_text("{}")
        raise ValueError("disk full")
    assert out.is_dir() and _names(out) == [] and _names(tmp_path) == ["ds"]
    with write_folder_atomically(out) as partial:
        (partial / "info.json").write_text("{}")
    assert _tree(out) == {"info.json": b"{}"}


def test_a_folder_filled_meanwhile_is_kept_untouched(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    with (
        pytest.raises(ConfigError, match=r"ds: cannot put the new folder in place"),
        write_folder_atomically(out, ConfigError) as partial,
    ):
        (partial / "info.json").write_text('{"new": true}')
        out.mkdir()  # another export finished first
        (out / "info.json").write_text('{"good": true}')
    assert _tree(out) == {"info.json": b'{"good": true}'}
    assert _names(tmp_path) == ["ds"]


def test_the_folder_gets_the_usual_permissions(tmp_path: Path) -> None:
    with write_folder_atomically(tmp_path / "ds"):
        pass
    (tmp_path / "plain").mkdir()
    assert (tmp_path / "ds").stat().st_mode == (tmp_path / "plain").stat().st_mode
