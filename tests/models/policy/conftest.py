"""Fixtures for the BC tests: an ingested store and its exported dataset folder."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from bc_factories import START_NS, Drive, ingest_drives, sim_robot

from models.datasets.bc import ExportSummary, export_bc_dataset
from topomap.store import Store


@pytest.fixture(scope="session")
def exported(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, ExportSummary, list[Path]]:
    """Two recordings (the second with a 2 s camera gap) exported at 56 px.

    Session-scoped: ingesting and exporting are the expensive part and no test changes them.
    """
    tmp = tmp_path_factory.mktemp("bc")
    robot = sim_robot()
    with Store.open(tmp / "store.sqlite") as store:
        paths = ingest_drives(
            store, tmp, robot,
            [Drive(ticks=40), Drive(ticks=50, start_ns=START_NS + 10**12, gap_after_tick=15)],
        )  # fmt: skip
        summary = export_bc_dataset(store, ["m"], tmp / "dataset", image_size_px=56)
    return tmp / "dataset", summary, paths


@pytest.fixture(scope="session", autouse=True)
def _headless_gl() -> None:
    # MuJoCo picks its GL backend when first imported; the evaluation imports it lazily.
    os.environ.setdefault("MUJOCO_GL", "egl")
