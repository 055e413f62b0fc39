"""Labels per point of accuracy: fine-tune the shipped Trav_θ on N edges chosen by each queue.

The family: 30 m x 30 m simulated sites with ``--obstacle-scale 4`` (four times the trees, logs
and rocks), denser than anything in the shipped model's training mix (scales 1 and 2.5).

- Pool sites (default 920-925) are recorded and ingested into ``WORK/pool.sqlite`` and scored
  with the shipped model; nobody has labelled them.
- Held-out sites (default 930-933) go into ``WORK/heldout.sqlite``, labelled by the oracle; they
  only score models.
- For every queue, budget N and seed: a copy of the pool store, where the simulated annotator
  (``topomap sim label --queue Q --model trav-sim --limit n --annotator sim``) labels n = N /
  (number of pool maps) edges of each pool map, the first n that queue would offer a person;
  ``random`` picks them uniformly with the seed. ``topomap train trav --init trav-sim`` then
  fine-tunes on those labels alone (``--annotators sim``), and ``eval trav`` scores the result on
  the held-out sites at 0.5 and at the fine-tuned model's own threshold.

Writes ``WORK/results.json`` and, with ``--plot``, the figure and table in ``docs/learning/``.
Usage::

    .venv/bin/python benchmarks/label_budget.py --work runs/label-budget prepare
    .venv/bin/python benchmarks/label_budget.py --work runs/label-budget run \\
        --budgets 50,100,200,400 --queues uncertain,frontier-paths,random --seeds 0,1,2
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from eval_trav_sim import prepare_site
from sim_steps import REPO, TOPOMAP, parse_sites, run_step

from models.datasets.trav import Split, TravIndex, export_trav_dataset, load_trav_index
from models.trav.evaluate import binary_metrics, edge_level, roc_auc
from models.trav.predict import TravPredictor, score_index
from robot.sim.annotator import judge_edges, offered_edges
from topomap.model import Traversability
from topomap.queue import QueueKind
from topomap.store import ORACLE_ANNOTATOR, LabelRecord, Store

FAMILY_SCALE = 4.0
SIZE = "30x30"
MINUTES = 3.0
ROBOT = REPO / "data" / "robots" / "sim-husky.yaml"
SHIPPED = REPO / "data" / "models" / "trav-sim"
SHIPPED_NAME = "trav-sim"
ANNOTATOR = "sim-annotator"


def site_name(site: int) -> str:
    """The store's site name of a family site (as ``prepare_site`` names it)."""
    return f"sim-{site}-{SIZE}-o{FAMILY_SCALE:g}"


def prepare_pool_site(work: Path, db: Path, site: int) -> None:
    """Record and ingest one pool site, with no labels (skipping the steps already done)."""
    name = f"s{site}"
    bag = work / f"{name}.mcap"
    ingested = work / f"{name}.ingest.log"
    if ingested.is_file():
        return
    print(f"pool site {site} ({SIZE} m, {MINUTES} min, obstacles x{FAMILY_SCALE:g})", flush=True)
    if not (work / f"{name}.mcap.sim.json").is_file():
        run_step(
            [
                *TOPOMAP, "-q", "sim", "record", "--site", str(site), "--size", SIZE,
                "--minutes", str(MINUTES), "--out", str(bag), "--seed", str(site),
                "--robot", str(ROBOT), "--no-picture", "--obstacle-scale", str(FAMILY_SCALE),
            ],
            work / f"{name}.record.log",
        )  # fmt: skip
    run_step(
        [
            *TOPOMAP, "-q", "ingest", str(bag), "--db", str(db), "--robot", str(ROBOT),
            "--site", site_name(site), "--map", name,
        ],
        work / f"{name}.ingest.tmp",
    )  # fmt: skip
    (work / f"{name}.ingest.tmp").replace(ingested)


def prepare(work: Path, pool: list[int], heldout: list[int]) -> None:
    """Record, ingest (and for held-out sites oracle-label) every family site."""
    (work / "pool").mkdir(parents=True, exist_ok=True)
    (work / "heldout").mkdir(parents=True, exist_ok=True)
    for site in heldout:
        prepare_site(
            work / "heldout", work / "heldout.sqlite", site, SIZE, MINUTES, ROBOT, FAMILY_SCALE
        )
    for site in pool:
        prepare_pool_site(work / "pool", work / "pool.sqlite", site)


def score_pool(work: Path, pool: list[int]) -> None:
    """Score the pool maps with the shipped Trav_θ once (the queues rank by it)."""
    done = work / "pool.scored.log"
    if done.is_file():
        return
    maps = ",".join(f"s{site}" for site in pool)
    run_step(
        [*TOPOMAP, "-q", "predict", "trav", "--db", str(work / "pool.sqlite"),
         "--model", str(SHIPPED), "--map", maps, "--name", SHIPPED_NAME],
        work / "pool.scored.tmp",
    )  # fmt: skip
    (work / "pool.scored.tmp").replace(done)


def oracle_verdicts(work: Path, pool: list[int]) -> dict[str, dict[int, Traversability]]:
    """Map -> edge -> the oracle's verdict, judged once per pool map and kept in WORK."""
    cache = work / "pool.verdicts.json"
    if not cache.is_file():
        out: dict[str, dict[str, str]] = {}
        with Store.open(work / "pool.sqlite", create=False) as store:
            for site in pool:
                info = store.get_map(f"s{site}")
                run = judge_edges(store, info)
                out[info.name] = {str(lab.edge_index): lab.state.value for lab in run.labels}
                print(f"  oracle verdicts of {info.name}: {len(run.labels)} edges", flush=True)
        cache.write_text(json.dumps(out))
    raw = json.loads(cache.read_text())
    return {m: {int(e): Traversability(v) for e, v in edges.items()} for m, edges in raw.items()}


def label_budget(
    db: Path,
    verdicts: dict[str, dict[int, Traversability]],
    queue: str,
    per_map: int,
    seed: int,
) -> dict[str, int]:
    """The simulated annotator's labels on every pool map of ``db``: what ``sim label --queue Q
    --model trav-sim --limit N [--shuffle-seed S]`` writes, with the oracle's verdicts judged
    once instead of once per run. Returns the label counts by state."""
    counts = {state.value: 0 for state in Traversability}
    with Store.open(db, create=False) as store:
        for name, truth in verdicts.items():
            info = store.get_map(name)
            built = store.load_built(info.id)
            assert built is not None
            kind = QueueKind.UNCERTAIN if queue == "random" else QueueKind.parse(queue)
            draw = seed * 1000 + info.id if queue == "random" else None
            ranked = offered_edges(store, info.id, built.topo, kind, SHIPPED_NAME, draw)
            records = []
            for rank, edge in enumerate(ranked[:per_map], start=1):
                state = truth.get(edge, Traversability.UNKNOWN)
                counts[state.value] += 1
                note = f"simulated annotator, {queue} queue #{rank}"
                records.append(LabelRecord(edge, state, ANNOTATOR, note))
            store.add_labels(info.id, records)
    return counts


def heldout_index(work: Path, heldout: list[int]) -> TravIndex:
    """The held-out sites' oracle-labelled samples, exported once."""
    folder = work / "heldout-index"
    if not folder.is_dir():
        with Store.open(work / "heldout.sqlite", create=False) as store:
            export_trav_dataset(
                store,
                {f"s{site}": Split.TEST for site in heldout},
                folder,
                annotators=[ORACLE_ANNOTATOR],
            )
    return load_trav_index(folder)


def score_model(model: Path, index: TravIndex, heldout: list[int]) -> dict[str, Any]:
    """Edge-level metrics (Definition 2) pooled over the held-out maps, at the model's own
    threshold and at 0.5, and the AUC."""
    with tempfile.TemporaryDirectory() as tmp:
        predictor = TravPredictor.from_checkpoint(model, cache_root=Path(tmp))
        labels, probs = [], []
        for site in heldout:
            part = index.select(maps=[f"s{site}"])
            p = score_index(predictor, part)
            _, lab, prob = edge_level(
                part.columns["edge_index"].astype(np.int64),
                part.columns["label"].astype(np.int64),
                p,
            )
            labels.append(lab)
            probs.append(prob)
    y, q = np.concatenate(labels), np.concatenate(probs)
    stats = json.loads((model / "stats.json").read_text())
    threshold = float(stats.get("threshold", 0.5))
    out: dict[str, Any] = {"auc": roc_auc(y, q), "threshold": threshold, "edges": len(y),
                           "untraversable": int((y == 0).sum())}  # fmt: skip
    for key, thr in (("at_threshold", threshold), ("at_0.5", 0.5)):
        out[key] = binary_metrics(y, (q >= thr).astype(np.int64)).to_dict()
    return out


def run_one(
    work: Path, pool: list[int], heldout: list[int], queue: str, budget: int, seed: int,
    epochs: int | None,
) -> dict[str, Any]:  # fmt: skip
    """Label ``budget`` edges by ``queue`` on a copy of the pool store, fine-tune, score."""
    folder = work / "runs" / f"{queue}-{budget}-s{seed}"
    result_file = folder / "result.json"
    if result_file.is_file():
        return dict(json.loads(result_file.read_text()))
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    db = folder / "pool.sqlite"
    shutil.copyfile(work / "pool.sqlite", db)
    began = time.perf_counter()
    verdicts = oracle_verdicts(work, pool)
    counts = label_budget(db, verdicts, queue, budget // len(pool), seed)
    args = [
        *TOPOMAP, "-q", "train", "trav", "--db", str(db), "--out", str(folder / "model"),
        "--maps", ",".join(f"s{site}" for site in pool), "--annotators", ANNOTATOR,
        "--init", SHIPPED_NAME, "--train.seed", str(seed),
    ]  # fmt: skip
    if epochs is not None:
        args += ["--train.epochs", str(epochs)]
    run_step(args, folder / "train.log")
    result = {
        "queue": queue, "budget": budget, "seed": seed, "labels": counts,
        "heldout": score_model(folder / "model", heldout_index(work, heldout), heldout),
        "wall_s": round(time.perf_counter() - began, 1),
    }  # fmt: skip
    result_file.write_text(json.dumps(result, indent=1))
    db.unlink()  # the copy is 100+ MB; the labels are in the model's dataset folder
    return result


def report(work: Path, out: Path) -> None:
    """Plot balanced accuracy and FP rate against labels per queue; write the table."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    results = json.loads((work / "results.json").read_text())
    base = next(r for r in results if r["queue"] == "none")["heldout"]
    queues = sorted({r["queue"] for r in results} - {"none"})
    budgets = sorted({r["budget"] for r in results} - {0})
    rows, series = [], {}
    for queue in queues:
        for budget in budgets:
            runs = [r["heldout"] for r in results if r["queue"] == queue and r["budget"] == budget]
            if not runs:
                continue
            cols = {}
            for key, get in (
                ("bal", lambda h: h["at_threshold"]["balanced_accuracy"]),
                ("fp", lambda h: h["at_threshold"]["fp_rate"]),
                ("acc", lambda h: h["at_threshold"]["accuracy"]),
                ("auc", lambda h: h["auc"]),
                ("bal05", lambda h: h["at_0.5"]["balanced_accuracy"]),
                ("fp05", lambda h: h["at_0.5"]["fp_rate"]),
            ):
                values = np.array([get(h) for h in runs])
                cols[key] = (float(values.mean()), float(values.std()))
            series.setdefault(queue, []).append((budget, cols))
            rows.append((queue, budget, len(runs), cols))
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for queue, points in series.items():
        x = [b for b, _ in points]
        for ax, key in zip(axes, ("bal", "fp"), strict=True):
            mean = [c[key][0] for _, c in points]
            std = [c[key][1] for _, c in points]
            ax.errorbar(x, mean, yerr=std, marker="o", capsize=3, label=queue)
    for ax, key, title in zip(axes, ("bal", "fp"), ("balanced accuracy", "FP rate"), strict=True):
        value = base["at_threshold"]["balanced_accuracy" if key == "bal" else "fp_rate"]
        ax.axhline(value, color="grey", linestyle="--", label="shipped, no labels")
        ax.set_xscale("log", base=2)
        ax.set_xticks(budgets, [str(b) for b in budgets])
        ax.set_xlabel("labels (edges) from the queue")
        ax.set_title(f"{title} on held-out dense sites")
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "label-budget.png", dpi=120)
    lines = [
        "| queue | labels | runs | balanced acc. | FP rate | accuracy | AUC | bal. acc. @0.5 "
        "| FP @0.5 |",
        "|---|---|---|---|---|---|---|---|---|",
        f"| shipped trav-sim | 0 | 1 | {base['at_threshold']['balanced_accuracy']:.3f} | "
        f"{base['at_threshold']['fp_rate']:.1%} | {base['at_threshold']['accuracy']:.1%} | "
        f"{base['auc']:.3f} | {base['at_0.5']['balanced_accuracy']:.3f} | "
        f"{base['at_0.5']['fp_rate']:.1%} |",
    ]
    for queue, budget, n, c in rows:
        lines.append(
            f"| {queue} | {budget} | {n} | {c['bal'][0]:.3f} ± {c['bal'][1]:.3f} | "
            f"{c['fp'][0]:.1%} ± {c['fp'][1]:.1%} | {c['acc'][0]:.1%} ± {c['acc'][1]:.1%} | "
            f"{c['auc'][0]:.3f} ± {c['auc'][1]:.3f} | {c['bal05'][0]:.3f} | {c['fp05'][0]:.1%} |"
        )
    (out / "label-budget.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, default=REPO / "runs" / "label-budget")
    parser.add_argument("--pool", default="920-925", help="pool sites (labels come from here)")
    parser.add_argument("--heldout", default="930-933", help="held-out sites (scoring only)")
    sub = parser.add_subparsers(dest="stage", required=True)
    sub.add_parser("prepare", help="record and ingest the family's sites")
    run = sub.add_parser("run", help="label, fine-tune and score every configuration")
    run.add_argument("--queues", default="uncertain,frontier-paths,random")
    run.add_argument("--budgets", default="50,100,200,400")
    run.add_argument("--seeds", default="0,1")
    run.add_argument("--epochs", type=int, default=None, help="default: --init's fine-tuning")
    plot = sub.add_parser("report", help="plot and tabulate WORK/results.json")
    plot.add_argument("--out", type=Path, default=REPO / "docs" / "learning")
    args = parser.parse_args()
    if args.stage == "report":
        report(args.work, args.out)
        return
    pool, heldout = parse_sites(args.pool), parse_sites(args.heldout)
    if args.stage == "prepare":
        prepare(args.work, pool, heldout)
        return
    score_pool(args.work, pool)
    index = heldout_index(args.work, heldout)
    shipped = score_model(SHIPPED, index, heldout)
    results: list[dict[str, Any]] = [{"queue": "none", "budget": 0, "seed": 0, "heldout": shipped}]
    for budget in parse_sites(args.budgets):
        for queue in args.queues.split(","):
            for seed in parse_sites(args.seeds):
                result = run_one(args.work, pool, heldout, queue, budget, seed, args.epochs)
                at = result["heldout"]["at_threshold"]
                print(
                    f"{queue:>15} {budget:4d} labels seed {seed}: balanced accuracy "
                    f"{at['balanced_accuracy']:.3f}, FP {at['fp_rate']:.1%}, accuracy "
                    f"{at['accuracy']:.1%}, AUC {result['heldout']['auc']:.3f}",
                    flush=True,
                )
                results.append(result)
    (args.work / "results.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
