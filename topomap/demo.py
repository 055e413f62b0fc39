"""``topomap demo``: the sample site, from recording to map to labeling, in one command."""

from __future__ import annotations

import json
import logging
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path
from typing import TYPE_CHECKING

from topomap.errors import StoreError, TopomapError
from topomap.resources import SIM_ROBOT, data_file

if TYPE_CHECKING:
    from topomap.store.target import StoreTarget

logger = logging.getLogger(__name__)

SAMPLE_DIR = data_file("sample")
SHIPPED_TRAV = data_file("models", "trav-sim")
"""The shipped Trav_θ, whose predictions the demo writes into its store."""
DEMO_MODEL = "trav-sim"
"""The name the demo's predictions carry in the store (``--model`` of the labeling app)."""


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
    db: str = "runs/demo.sqlite",
    recording: Path | None = None,
    robot: Path = SIM_ROBOT,
    predict: bool = True,
    label: bool = True,
    host: str = "127.0.0.1",
    port: int = 8080,
) -> None:
    """Ingest the sample site recording, score its edges with Trav_θ, then open the labeling app.

    The shipped Trav_θ (``data/models/trav-sim``, trained on simulated sites) scores every edge
    once, so the app's uncertain and disagreement queues and its review have a model to show
    (as model ``trav-sim``) on a first run.

    Examples:
        topomap demo
        topomap demo --no-label            # stop after printing the map summary
        topomap demo --no-predict --no-label
        topomap demo --db /tmp/demo.sqlite --port 8090

    Args:
        db: The store to create or reuse (ingest is idempotent; an older schema is migrated).
        recording: The recording to ingest (default: the sample in data/sample/).
        robot: Robot config of the recording.
        predict: Score the map with the shipped Trav_θ (once per store; needs the ml extra).
        label: Open the labeling app on the map afterwards (when it is installed).
        host: Address the labeling app binds.
        port: Port of the labeling app.
    """
    from topomap.ingest.pipeline import ingest_recording
    from topomap.robot_config import load_robot_config
    from topomap.store.store import Store
    from topomap.store.target import parse_db

    source = recording or find_sample_recording(SAMPLE_DIR)
    config = load_robot_config(robot)
    target = parse_db(db)
    if target.path is not None:
        target.path.parent.mkdir(parents=True, exist_ok=True)
    with Store.open(target, upgrade=True) as store:  # the demo's own store: migrate it in place
        # The site is named as the simulator names it, so `topomap sim label` finds its truth.
        site = source.name.removesuffix(".mcap").removesuffix(".bag")
        result = ingest_recording(store, source, config, site=site, map_name="sample")
        info = store.get_map("sample")
        stats = store.stats(info.id)
    verb = "already in" if result.is_duplicate else "ingested into"
    print(f"{source} {verb} {target}, map 'sample':")
    print(json.dumps(stats.to_dict(), indent=2))
    commands = {ep.name: ep for ep in entry_points(group="topomap.commands")}
    model = _predict(target, commands) if predict else None
    if not label:
        return
    if "label" not in commands:
        logger.warning("the labeling app is not installed; stopping after the map summary")
        return
    print(f"opening the labeling app on http://{host}:{port} (Ctrl-C to stop)")
    queue = "uncertain" if model else "frontier"
    commands["label"].load()(
        db=target.url, map="sample", host=host, port=port, model=model, queue=queue
    )


def _feature_cache(db: StoreTarget) -> Path:
    """Where the demo keeps Trav_θ's image features: beside its SQLite file, else in /tmp."""
    if db.path is not None:
        return db.path.parent / f"{db.path.stem}-features"
    import tempfile

    return Path(tempfile.gettempdir()) / "topomap-demo-features"


def _predict(db: StoreTarget, commands: dict[str, EntryPoint]) -> str | None:
    """Score the sample map with the shipped Trav_θ unless the store has its predictions.

    Returns:
        The model's name in the store, or None when the models are not installed.
    """
    from topomap.store.store import Store

    if "predict.trav" not in commands:
        logger.warning("the models are not installed (the ml extra); the map stays unscored")
        return None
    with Store.open(db, create=False) as store:
        map_id = store.get_map("sample").id
        try:
            scored = store.edge_predictions(map_id, DEMO_MODEL)
        except StoreError:  # no such model yet: this store was never scored
            scored = {}
    if scored:
        print(f"map 'sample' already scored by {DEMO_MODEL} ({len(scored)} edges)")
        return DEMO_MODEL
    print(f"scoring map 'sample' with the shipped Trav_θ ({SHIPPED_TRAV})")
    commands["predict.trav"].load()(
        db=db.url, model=SHIPPED_TRAV, map="sample", name=DEMO_MODEL,
        cache=_feature_cache(db),
    )  # fmt: skip
    return DEMO_MODEL
