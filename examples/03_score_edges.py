"""Score a map's edges with the shipped traversability network Trav_θ.

Trav_θ (``data/models/trav-sim``, trained on simulated sites; its card is ``MODEL.md`` there)
looks at one camera image and the other node's place in it and says how likely the robot can
drive there; an edge combines the images of both ends that see the other end (Definition 2).
This example builds the sample map, scores every edge seen in some image on the CPU, writes the
predictions into the store as model ``trav-sim``, and reads the map back with edge states
resolved at 0.5 and at the threshold the model was validated at. It also compares the
probabilities with ``check.json``, the outputs recorded when the model was trained.

    python examples/03_score_edges.py [--out FOLDER]
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import tyro

from models.shipped import SHIPPED_TRAV
from models.trav.predict import TravPredictor
from models.trav.scoring import predict_map, write_predictions
from topomap.demo import SAMPLE_DIR, find_sample_recording
from topomap.ingest.pipeline import ingest_recording
from topomap.model import Traversability
from topomap.resources import SIM_ROBOT
from topomap.robot_config import load_robot_config
from topomap.store import Store


def main(out: Path | None = None) -> None:
    """Score the sample map with Trav_θ and print the edge states it gives.

    Args:
        out: Folder for the store and the feature cache (default: a new temporary folder).
    """
    folder = out or Path(tempfile.mkdtemp(prefix="topomap-ex03-"))
    folder.mkdir(parents=True, exist_ok=True)
    predictor = TravPredictor.from_checkpoint(SHIPPED_TRAV, cache_root=folder / "features")
    config = json.loads((SHIPPED_TRAV / "config.json").read_text())
    threshold = float(json.loads((SHIPPED_TRAV / "metrics.json").read_text())["threshold"])
    with Store.open(folder / "sample.sqlite") as store:
        recording, robot = find_sample_recording(SAMPLE_DIR), load_robot_config(SIM_ROBOT)
        ingest_recording(store, recording, robot, site="sim-7-20x20", map_name="sample")
        prediction = predict_map(store, "sample", predictor)
        write_predictions(store, "sample", "trav-sim", prediction, checkpoint=str(SHIPPED_TRAV),
                          config=config, label_snapshot_id=None)  # fmt: skip
        map_id = store.get_map("sample").id
        states = {t: store.load_map(map_id, model="trav-sim", threshold=t).edge_states
                  for t in (0.5, threshold)}  # fmt: skip

    probabilities = prediction.edge_probabilities  # edge index -> P(traversable)
    pairs = len(prediction.image_probabilities)
    print(f"Trav_θ scored {len(probabilities)} edges from {pairs} image-goal pairs")
    uncertain = sorted(probabilities, key=lambda e: abs(probabilities[e] - 0.5))[:3]
    print("most uncertain edges: " + ", ".join(f"{e} ({probabilities[e]:.2f})" for e in uncertain))
    for t, codes in states.items():
        counts = {s.value: int((codes == s.code).sum()) for s in Traversability}
        print(f"edge states at threshold {t:.3f}: {counts}")
    check = json.loads((SHIPPED_TRAV / "check.json").read_text())["edge_probabilities"]
    worst = max(abs(probabilities[int(e)] - p) for e, p in check.items())
    print(f"largest difference from check.json over {len(check)} edges: {worst:.5f}")


if __name__ == "__main__":
    tyro.cli(main)
