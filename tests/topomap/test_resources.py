from __future__ import annotations

import tomllib
from pathlib import Path

from setuptools import find_packages

from topomap.resources import data_dir, data_file

REPO = Path(__file__).resolve().parents[2]


def test_data_file_finds_the_shipped_files() -> None:
    assert data_dir() == REPO / "data"
    assert data_file("robots", "husky-oakd.yaml").is_file()
    assert data_file("backbones", "small-sim.safetensors").is_file()
    assert data_file("sample").is_dir()


def test_the_wheel_lists_every_code_package_and_ships_data_as_topomap_data() -> None:
    setuptools = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = find_packages(str(REPO), include=["topomap*", "models*", "labeltool*", "robot*"])
    assert set(setuptools["packages"]) == {*found, "topomap_data"}
    assert setuptools["package-dir"] == {"topomap_data": "data"}
    assert setuptools["package-data"]["topomap_data"] == ["**/*"]
