"""The learning loop in simulation: explore, label what matters, fine-tune, explore again.

One new simulated site, K rounds. Round r:

1. ``topomap explore --sim SITE --trav MODEL_r`` (π_θ: the shipped ``bc-sim``) writes map
   ``round{r}`` into ``WORK/loop.sqlite``, its edges with MODEL_r's predictions;
2. the oracle labels that map (``topomap sim label``, annotator ``oracle``): only to score MODEL_r
   (``eval trav``); oracle labels never enter a queue or a training set;
3. the simulated annotator labels the first N edges of the map's queue (``topomap sim label
   --queue Q --model trav:MODEL_r --limit N``), as a person at the app would;
4. ``topomap train trav --init MODEL_r`` fine-tunes on every annotator label so far: MODEL_{r+1}.

MODEL_1 is the shipped ``data/models/trav-sim``. Prints, per round, coverage, interventions per
100 m (total and Trav_θ's: cause ``traversability``), and MODEL_r's edge accuracy, FP rate and
balanced accuracy on that round's map at 0.5 (the explorer's planning threshold); writes
``WORK/loop.json``. A rerun reuses the explorations, labels and models WORK holds. Usage::

    .venv/bin/python benchmarks/learning_loop.py --work runs/loop --site 2201 --rounds 3 \\
        --labels-per-round 100 --queue uncertain
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path
from typing import Any

from sim_steps import REPO, TOPOMAP, run_step

SHIPPED = REPO / "data" / "models" / "trav-sim"
ANNOTATOR = "sim-annotator"


def explore(work: Path, site: int, r: int, model: Path, minutes: float) -> dict[str, Any]:
    """Round ``r``'s exploration with Trav_θ ``model``; its report."""
    out = work / f"round{r}"
    report = out / "report.json"
    if not report.is_file():
        shutil.rmtree(out, ignore_errors=True)
        run_step(
            [*TOPOMAP, "-q", "explore", "--sim", str(site), "--db", str(work / "loop.sqlite"),
             "--out", str(out), "--map", f"round{r}", "--trav", str(model),
             "--max-minutes", str(minutes), "--no-mcap"],
            work / f"round{r}.explore.log",
        )  # fmt: skip
    return dict(json.loads(report.read_text()))


def score(work: Path, r: int, model: Path) -> dict[str, Any]:
    """Oracle-label round ``r``'s map (once) and score ``model`` on it, edge level, at 0.5: the
    threshold the explorer plans with (``--plan-threshold`` default), whatever threshold the
    model was validated at."""
    db = str(work / "loop.sqlite")
    oracle = work / f"round{r}.oracle.json"
    if not oracle.is_file():
        out = run_step(
            [*TOPOMAP, "-q", "sim", "label", "--db", db, "--map", f"round{r}", "--json"],
            work / f"round{r}.oracle.log",
        )
        oracle.write_text(out)
    out = run_step(
        [*TOPOMAP, "-q", "eval", "trav", "--db", db, "--model", str(model), "--maps",
         f"round{r}", "--annotators", "oracle", "--out", str(work / f"round{r}-eval"), "--json",
         "--threshold", "0.5"],
        work / f"round{r}.eval.log",
    )  # fmt: skip
    return dict(json.loads(out.strip().splitlines()[-1]))


def label_and_finetune(work: Path, r: int, model: Path, queue: str, labels: int, seed: int) -> Path:
    """The annotator labels ``labels`` edges of round ``r``'s queue; fine-tune ``model``."""
    db = str(work / "loop.sqlite")
    done = work / f"round{r}.labels.json"
    if not done.is_file():
        out = run_step(
            [*TOPOMAP, "-q", "sim", "label", "--db", db, "--map", f"round{r}", "--queue", queue,
             "--model", f"trav:{model.name}", "--limit", str(labels), "--annotator", ANNOTATOR,
             "--json"],
            work / f"round{r}.annotate.log",
        )  # fmt: skip
        done.write_text(out)
    nxt = work / f"trav-r{r + 1}"
    if not (nxt / "stats.json").is_file():
        shutil.rmtree(nxt, ignore_errors=True)
        run_step(
            [*TOPOMAP, "-q", "train", "trav", "--db", db, "--out", str(nxt),
             "--maps", ",".join(f"round{i}" for i in range(1, r + 1)),
             "--annotators", ANNOTATOR, "--init", str(model), "--train.seed", str(seed)],
            work / f"round{r}.train.log",
        )  # fmt: skip
    return nxt


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, default=REPO / "runs" / "loop")
    parser.add_argument("--site", type=int, default=2201, help="a site no model has seen")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--labels-per-round", type=int, default=100)
    parser.add_argument("--queue", default="uncertain")
    parser.add_argument("--max-minutes", type=float, default=15.0, help="per exploration")
    parser.add_argument("--seed", type=int, default=0, help="fine-tuning seed")
    args = parser.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    model, rows = SHIPPED, []
    for r in range(1, args.rounds + 1):
        print(f"round {r}: Trav_θ {model}", flush=True)
        report = explore(args.work, args.site, r, model, args.max_minutes)
        trav = score(args.work, r, model)
        rates = report["interventions_per_100m"]
        row = {
            "round": r, "model": str(model), "coverage": report["coverage"],
            "distance_m": report["distance_m"], "interventions": report["interventions"],
            "interventions_per_100m": rates, "trav_accuracy": trav["accuracy"],
            "trav_fp_rate": trav["fp_rate"], "trav_balanced_accuracy": trav["balanced_accuracy"],
            "trav_edges": trav["n"],
        }  # fmt: skip
        rows.append(row)
        print(
            f"  coverage {report['coverage']:.1%}, {report['distance_m']:.0f} m, "
            f"{rates.get('total', 0):.1f} interventions / 100 m "
            f"({rates.get('traversability', 0):.1f} Trav_θ); Trav_θ on this map: accuracy "
            f"{trav['accuracy']:.1%}, FP {trav['fp_rate']:.1%}, balanced "
            f"{trav['balanced_accuracy']:.3f}",
            flush=True,
        )
        if r < args.rounds:
            model = label_and_finetune(
                args.work, r, model, args.queue, args.labels_per_round, args.seed
            )
    (args.work / "loop.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
