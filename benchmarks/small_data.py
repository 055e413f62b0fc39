"""A lab's first small dataset: Trav_θ from scratch against fine-tuning the shipped model.

Three unseen dense sites (the label-budget family, ``label_budget.py``: 30 m x 30 m,
``--obstacle-scale 4``, 3 minutes of expert driving each), every edge oracle-labelled
(``topomap sim label``). Two trainings on them with the defaults:

- scratch: ``topomap train trav --backbone small --trav.freeze-backbone True --maps A,B,C
  --annotators oracle`` (the shipped model's recipe: the pre-trained small backbone frozen, its
  tokens cached; trained end to end, the default for ``small``, one epoch of these 2,082
  samples took 5 min here);
- fine-tuned: ``--init trav-sim`` instead (its architecture, frozen backbone included).

Both hold out one of the three sites for validation (threshold, epoch, fitness verdict) and are
scored on the four held-out family sites as ``label_budget.py`` scores its models (Definition 2,
pooled, at the model's threshold and at 0.5, and the AUC). Needs
``label_budget.py prepare`` first. Usage::

    .venv/bin/python benchmarks/small_data.py --work runs/label-budget
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from label_budget import heldout_index, score_model
from sim_steps import REPO, TOPOMAP, parse_sites, run_step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, default=REPO / "runs" / "label-budget")
    parser.add_argument("--sites", default="920-922", help="the lab's three sites")
    parser.add_argument("--heldout", default="930-933")
    args = parser.parse_args()
    folder = args.work / "small-data"
    folder.mkdir(parents=True, exist_ok=True)
    db = folder / "lab.sqlite"
    maps = [f"s{site}" for site in parse_sites(args.sites)]
    if not db.is_file():
        shutil.copyfile(args.work / "pool.sqlite", folder / "lab.tmp")
        for name in maps:
            run_step(
                [*TOPOMAP, "-q", "sim", "label", "--db", str(folder / "lab.tmp"), "--map", name],
                folder / f"{name}.label.log",
            )
        (folder / "lab.tmp").replace(db)
    heldout = parse_sites(args.heldout)
    index = heldout_index(args.work, heldout)
    results = {}
    for run, extra in (
        ("scratch", ["--backbone", "small", "--trav.freeze-backbone", "True"]),
        ("init", ["--init", "trav-sim"]),
    ):
        model = folder / run
        if not (model / "stats.json").is_file():
            shutil.rmtree(model, ignore_errors=True)
            run_step(
                [*TOPOMAP, "-q", "train", "trav", "--db", str(db), "--out", str(model),
                 "--maps", ",".join(maps), "--annotators", "oracle", *extra],
                folder / f"{run}.train.log",
            )  # fmt: skip
        stats = json.loads((model / "stats.json").read_text())
        scores = score_model(model, index, heldout)
        results[run] = {"heldout": scores, "fitness": stats.get("fitness"),
                        "warnings": stats.get("warnings")}  # fmt: skip
        h = scores["at_threshold"]
        print(
            f"{run:>8}: held-out FP rate {h['fp_rate']:.1%}, balanced accuracy "
            f"{h['balanced_accuracy']:.3f}, accuracy {h['accuracy']:.1%}, AUC "
            f"{scores['auc']:.3f} ({scores['edges']} edges, {scores['untraversable']} "
            f"untraversable); fitness {stats.get('fitness')}",
            flush=True,
        )
    (folder / "results.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
