"""Rebuild a shipped model from nothing: ``data/models/trav-sim`` or ``data/models/bc-sim``.

One command each (the same as ``scripts/rebuild-model NAME``)::

    .venv/bin/python benchmarks/rebuild_model.py trav-sim [--work runs/trav-rebuild]
    .venv/bin/python benchmarks/rebuild_model.py bc-sim [--work runs/bc-rebuild]

Each runs its simulated evaluation with the protocol in :data:`PROTOCOLS` (record the expert's
drives of every site, ingest them, label with the simulator's oracle or export the BC dataset,
train, evaluate on validation and unseen test sites: ``eval_trav_sim.py`` and
``eval_bc_sim.py`` say how), then installs the result into ``data/models/NAME`` in one step (a
temporary folder renamed into place): the checkpoint files, ``metrics.json`` (the validation
and test numbers), ``check.json`` (the model's outputs on the shipped sample map, which the
tests recompute) and ``MODEL.md``, the card, written from :data:`CARDS` and the metrics. Steps
already done in WORK are reused, so a rerun after a failure continues; ``--install-only``
installs what WORK holds.

Wall time measured here (2-core CPU, 2026-12-17, the two rebuilds side by side with other
work): trav-sim 86 min (68 sites recorded, 65 min of it; training 12 min), bc-sim about 75 min
(52 clean and 111 DART drives, 40 min; export 2-3 min; training 8.5 min; six evaluation sites
8 min).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from sim_steps import REPO

MODELS = REPO / "data" / "models"
SAMPLE_MAP = "sample"

PROTOCOLS: dict[str, dict[str, Any]] = {
    "trav-sim": {
        "script": "eval_trav_sim.py",
        "run": "trav-sim",
        "args": [
            "--train", "31-38", "--dense-train", "48-59", "--val", "39,40,45,46",
            "--dense-val", "60-63", "--test", "700-703", "--dense-test", "710-713",
            "--epochs", "10", "--run", "trav-sim",
        ],
        "files": ("config.json", "stats.json", "weights.safetensors"),
    },
    "bc-sim": {
        "script": "eval_bc_sim.py",
        "run": "bc-sim-37",
        "args": [
            "--train", "1-13", "--parts", "4", "--dart-sites", "14-30,68-87", "--val", "500-502",
            "--test", "1013-1015", "--goals", "20", "--name", "bc-sim-37",
        ],
        "files": ("config.json", "stats.json", "weights.safetensors", "train_config.json"),
    },
}  # fmt: skip
"""Per shipped model: the evaluation script, its run folder in WORK, its arguments, the files."""

COMMON_CARD = """
## Intended use

Simulated sites of topomap's MuJoCo forest (`topomap explore --sim SEED`, `topomap eval`), as
the default model of the simulated workflow and as the starting point for fine-tuning. It was
trained on rendered images only: it is **not** a model of real forest images, and a real robot
(`--ros1`) must be given models trained on its own data.

## Rebuild

`scripts/rebuild-model {name}` (or `.venv/bin/python benchmarks/rebuild_model.py {name}`)
regenerates this folder from nothing; its docstring gives the wall time. The protocol
(`PROTOCOLS` in `benchmarks/rebuild_model.py`):

    .venv/bin/python benchmarks/{script} --work WORK {args}

`check.json` holds the model's outputs on the shipped sample map (`data/sample/`); the tests
recompute them from these files.
"""

CARDS = {
    "trav-sim": """# trav-sim: Trav_θ for simulated forest sites

Trav_θ (paper Sec. IV-B) with the small backbone: `data/backbones/small-sim-deep.safetensors`
(96-wide tokens on a 14 px patch grid, pre-trained on simulator renderings of sites 5000-5179,
frozen), the paper's three 1x1 convs, and an MLP that reads the goal, whether the target is a
frontier node and the reduced features at the goal and along its route (goal pooling, the
defaults of `topomap train trav`). Input: one 224 x 224 camera image and the goal (the other
node) in that camera; output: the probability that the robot can drive to the goal.
Edges combine their images by Definition 2.

## Training

- Sites (30 m x 30 m, 3 min of expert driving each, three cameras, `topomap sim record --seed
  SITE`): ordinary density {train_sites}; dense (`--obstacle-scale 2.5`) {dense_train_sites}.
- Labels: the simulator's oracle (annotator `oracle`, `topomap sim label`), label snapshot
  {snapshot}; {samples} training samples (images x goals), {untrav} untraversable.
- Training seed {seed}, {epochs} epochs; checkpoint: the epoch with the best validation
  accuracy at the threshold that keeps the validation FP rate at or below 5 %.
- Validation (threshold {threshold:.3f}, the epoch): sites {val_sites}, dense {dense_val_sites}.
- A smaller protocol than the project's best Trav_θ so far (`deep2` of 2026-12-15, never
  shipped: 52 training sites, 90.7 % accuracy at 4.8 % FP on its test sites), chosen to rebuild
  in about an hour here.

## Metrics

Edge level (Definition 2), on sites no choice was made on: the test sites were added for
this model and used once. acc = accuracy, FP = untraversable edges predicted traversable, over
all untraversable edges.

{metrics_table}

Validation edge AUC {val_auc}.
""",
    "bc-sim": """# bc-sim: π_θ for simulated forest sites

The goal-conditioned behaviour-cloning policy π_θ (paper Sec. IV-C) on the small backbone
`data/backbones/small-sim.safetensors` (frozen, 112 px images of the three cameras), the
defaults of `topomap train bc` except the goal horizon l = 40 steps. It predicts a chunk of
ℓ = 5 actions (v, ω) at 5 Hz from h = 5 frames and the goal in the robot frame; the explorer
executes the first action and predicts again (MPC style).

## Training

- Clean expert drives: sites {train_sites}, {parts} drives of 60 s each (20 m x 20 m sites).
- DART drives (the expert's command plus correlated noise, the clean command as the label):
  sites {dart_sites}, 3 drives of 60 s each; drives that collided are left out.
- Hindsight relabelling of goals along each drive; best checkpoint by the validation loss on
  held-out episodes. Seed 0.
- The protocol of the project's best π_θ before it (`runs/bc-final` of 2026-12-15, never
  shipped: 0.92 of the goals on sites 1000-1002). The same protocol with DART drives on sites
  14-30 only tied it on validation (0.85, 8 collisions, 7.8 s against 0.85, 9, 7.1 s) and
  reached 0.73 on test sites 1010-1012; this one, with twice the DART sites, is kept.

## Metrics

Closed loop in the simulator (`topomap eval bc --sim SITE --goals 20`): 20 goals 3-6 m away per
site, reached within 0.5 m in 30 s. Validation sites chose nothing here (the settings are those
chosen in `benchmarks/eval_bc_sim.py`); test sites are new for this model and used once.

{metrics_table}
""",
}
"""The cards' model-specific text; numbers are filled in from the run."""

FAILURE_MODES = {
    "trav-sim": """
## Known failure modes

- Edges to frontier nodes are the hard part: a frontier node can stand inside a hazard (water,
  a slope, beside a trunk) that the backbone's 14 px patches barely resolve 2-3 m away. Edges
  between visited nodes are nearly always right.
- Its false positives are interventions waiting to happen in `topomap explore`.
- Renderings only: real images, other cameras or other light are out of distribution.
""",
    "bc-sim": """
## Known failure modes

- Goals behind an obstacle (a route much longer than the straight line): the policy turns
  toward the goal at once and can clip the log or trunk in between.
- Passes a goal with a lateral offset and stalls 0.7-1 m from it instead of turning back.
- Renderings only: real images and other robots are out of distribution.
""",
}


def _run(name: str, work: Path) -> None:
    protocol = PROTOCOLS[name]
    command = [
        sys.executable,
        str(REPO / "benchmarks" / protocol["script"]),
        "--work",
        str(work),
        *protocol["args"],
    ]
    print(" ".join(command), flush=True)
    subprocess.run(command, cwd=REPO, check=True)


def _pct(value: float) -> str:
    return f"{100 * value:.1f}"


def _trav_metrics(work: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    run = work / PROTOCOLS["trav-sim"]["run"]
    result = json.loads((run / "sim_result.json").read_text())
    stats = json.loads((run / "stats.json").read_text())
    at_thr = result["validation FP<=5 % threshold"]
    at_half = result["threshold 0.5"]
    best = stats.get("best") or {}
    metrics = {
        "threshold": stats["threshold"],
        "val_edge_auc": best.get("val_edge_auc"),
        "val_at_threshold": best.get("val_edge_at_threshold"),
        "test": {g: at_thr[g] for g in ("test", "dense test", "all test") if g in at_thr},
        "test_at_0.5": {g: at_half[g] for g in ("test", "dense test", "all test") if g in at_half},
        "per_site": {
            r["map"]: {k: r[k] for k in ("n", "accuracy", "f1", "fp_rate")}
            | {"negatives": sum(r["confusion"][0])}
            for r in at_thr["per_map"]
        },
    }
    rows = [
        "| sites | edges | untrav. | acc % | FP % | F1 % | at 0.5: acc / FP % |",
        "|" + "---|" * 7,
    ]
    names = {"test": "test, ordinary density (700-703)", "dense test": "test, dense (710-713)"}
    names["all test"] = "all test sites"
    for group, label in names.items():
        if group not in at_thr:
            continue
        g, h = at_thr[group], at_half[group]
        rows.append(
            f"| {label} | {g['n']} | {g['negatives']} | {_pct(g['accuracy'])} | "
            f"{_pct(g['fp_rate'])} | {_pct(g['f1'])} | {_pct(h['accuracy'])} / "
            f"{_pct(h['fp_rate'])} |"
        )
    for site, r in metrics["per_site"].items():
        rows.append(
            f"| {site} | {r['n']} | {r['negatives']} | {_pct(r['accuracy'])} | "
            f"{_pct(r['fp_rate'])} | {_pct(r['f1'])} | |"
        )
    data = stats.get("data", {})
    train_balance = data.get("balance", {}).get("train", {})
    train_cfg = stats.get("train", {}) if isinstance(stats.get("train"), dict) else {}
    fields = {
        "train_sites": "31-38",
        "dense_train_sites": "48-59",
        "val_sites": "39, 40, 45, 46",
        "dense_val_sites": "60-63",
        "snapshot": data.get("label_snapshot_id", "n/a"),
        "samples": f"{sum(train_balance.values()):,}",
        "untrav": f"{train_balance.get('untraversable', 0):,}",
        "seed": train_cfg.get("seed", 0),
        "epochs": train_cfg.get("epochs", 10),
        "threshold": stats["threshold"],
        "val_auc": f"{best.get('val_edge_auc', float('nan')):.3f}",
        "metrics_table": "\n".join(rows),
    }
    return metrics, fields


def _bc_metrics(work: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    run = PROTOCOLS["bc-sim"]["run"]
    metrics: dict[str, Any] = {}
    rows = ["| sites | success | collisions | mean time to goal (s) |", "|---|---|---|---|"]
    for group in ("validation", "test"):
        data = json.loads((work / f"{run}_{group}.json").read_text())
        metrics[group] = data
        for site, r in data["sites"].items():
            rows.append(
                f"| {group} {site} | {r['success_rate']:.2f} | {r['collisions']} | "
                f"{r['mean_time_s']:.1f} |"
            )
        p = data["pooled"]
        rows.append(
            f"| **{group}, pooled** | **{p['success_rate']:.2f}** | {p['collisions']:.0f} | "
            f"{p['mean_time_s']:.1f} |"
        )
    fields = {
        "train_sites": "1-13",
        "parts": 4,
        "dart_sites": "14-30 and 68-87",
        "metrics_table": "\n".join(rows),
    }
    return metrics, fields


def _sample_store(tmp: Path) -> Path:
    """The shipped sample recording ingested into a fresh store (as ``topomap demo`` does)."""
    db = tmp / "sample.sqlite"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "topomap.cli",
            "demo",
            "--db",
            str(db),
            "--no-label",
            "--no-predict",
        ],
        cwd=REPO,
        check=True,
        capture_output=True,
    )
    return db


def install(name: str, work: Path) -> Path:
    """Copy WORK's model into ``data/models/NAME`` with its metrics, check values and card."""
    from models.model_check import bc_check, trav_check, write_check
    from topomap.store import Store

    protocol = PROTOCOLS[name]
    source = work / protocol["run"]
    metrics, fields = (_trav_metrics if name == "trav-sim" else _bc_metrics)(work)
    MODELS.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=MODELS))
    staging.chmod(0o755)
    try:
        for file in protocol["files"]:
            shutil.copyfile(source / file, staging / file)
        (staging / "metrics.json").write_text(json.dumps(metrics, indent=1) + "\n")
        checker = trav_check if name == "trav-sim" else bc_check
        with tempfile.TemporaryDirectory() as tmp:
            sample = _sample_store(Path(tmp))
            with Store.open(sample, create=False) as store:
                check = checker(store, SAMPLE_MAP, staging)
        write_check(staging, check)
        card = CARDS[name].format(**fields) + FAILURE_MODES[name]
        card += COMMON_CARD.format(
            name=name, script=protocol["script"], args=" ".join(protocol["args"])
        )
        (staging / "MODEL.md").write_text(card)
        target = MODELS / name
        old = MODELS / f".{name}-old"
        shutil.rmtree(old, ignore_errors=True)
        if target.exists():
            target.rename(old)
        staging.rename(target)
        shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return target


def main() -> None:
    """Parse the arguments, run the protocol, install the model."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("name", choices=sorted(PROTOCOLS), help="the shipped model to rebuild")
    parser.add_argument("--work", type=Path, help="working folder (default runs/NAME-rebuild)")
    parser.add_argument(
        "--install-only", action="store_true", help="install what WORK holds, without running"
    )
    args = parser.parse_args()
    work = (args.work or REPO / "runs" / f"{args.name.split('-')[0]}-rebuild").resolve()
    began = time.perf_counter()
    if not args.install_only:
        _run(args.name, work)
    target = install(args.name, work)
    print(f"installed {target} ({time.perf_counter() - began:.0f} s)")


if __name__ == "__main__":
    main()
