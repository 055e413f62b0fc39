"""``topomap demo``: the sample site, from recording to map to labeling, in one command."""

from __future__ import annotations

import json
import logging
from importlib.metadata import entry_points
from pathlib import Path

from topomap.errors import TopomapError
from topomap.resources import data_file

logger = logging.getLogger(__name__)

SAMPLE_DIR = data_file("sample")
SIM_ROBOT = data_file("robots", "sim-husky.yaml")


def find_sample_recording(folder: Path) -> Path:
    """The sample recording in ``folder`` (an .mcap file, a ROS 2 bag folder or a .bag)."""
    candidates = sorted(folder.glob("*.mcap")) + sorted(folder.glob("*.bag"))
    candidates += sorted(p.parent for p in folder.glob("*/metadata.yaml"))
    if not candidates:
        raise TopomapError(
            f"no sample recording in {folder}; make one with `topomap sim record --site 7 "
            f"--minutes 1 --jpeg-quality 80 --out {folder}/sim-7-20x20`"
        )
    return candidates[0]


def demo(
    db: Path = Path("runs/demo.sqlite"),
    recording: Path | None = None,
    robot: Path = SIM_ROBOT,
    label: bool = True,
    host: str = "127.0.0.1",
    port: int = 8080,
) -> None:
    """Ingest the sample site recording into a store, print its map, then open the labeling app.

    Examples:
        topomap demo
        topomap demo --no-label            # stop after printing the map summary
        topomap demo --db /tmp/demo.sqlite --port 8090

    Args:
        db: The store to create or reuse (ingest is idempotent; an older schema is migrated).
        recording: The recording to ingest (default: the sample in data/sample/).
        robot: Robot config of the recording.
        label: Open the labeling app on the map afterwards (when it is installed).
        host: Address the labeling app binds.
        port: Port of the labeling app.
    """
    from topomap.ingest.pipeline import ingest_recording
    from topomap.robot_config import load_robot_config
    from topomap.store.store import Store

    source = recording or find_sample_recording(SAMPLE_DIR)
    config = load_robot_config(robot)
    db.parent.mkdir(parents=True, exist_ok=True)
    with Store.open(db, upgrade=True) as store:  # the demo's own store: migrate it in place
        # The site is named as the simulator names it, so `topomap sim label` finds its truth.
        site = source.name.removesuffix(".mcap").removesuffix(".bag")
        result = ingest_recording(store, source, config, site=site, map_name="sample")
        info = store.get_map("sample")
        stats = store.stats(info.id)
    verb = "already in" if result.is_duplicate else "ingested into"
    print(f"{source} {verb} {db}, map 'sample':")
    print(json.dumps(stats.to_dict(), indent=2))
    if not label:
        return
    commands = {ep.name: ep for ep in entry_points(group="topomap.commands")}
    if "label" not in commands:
        logger.warning("the labeling app is not installed; stopping after the map summary")
        return
    print(f"opening the labeling app on http://{host}:{port} (Ctrl-C to stop)")
    commands["label"].load()(db=str(db), map="sample", host=host, port=port)
