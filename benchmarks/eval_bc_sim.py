"""π_θ on simulated sites: record expert drives, ingest, export, train, closed loop on unseen sites.

Run by hand (the numbers of issue 7's "must show")::

    .venv/bin/python benchmarks/eval_bc_sim.py --work runs/bcsim --train 1-13 --val 500 \\
        --test 1000-1002 --goals 20

    # reuse an exported dataset instead of recording and ingesting again
    .venv/bin/python benchmarks/eval_bc_sim.py --work runs/bcsim --dataset runs/bc_data112 \\
        --val 500 --test 1000-1002

Every training site is driven ``--parts`` times by the simulator's expert (``topomap sim
record``, ``--minutes`` each, three cameras), ingested into one store as map ``sim-site<N>``
(``topomap ingest``) and exported as one 5 Hz BC dataset (``topomap export bc-dataset``). Then
``topomap train bc`` fits π_θ with the small backbone (best checkpoint by the validation loss on
held-out training episodes), ``topomap eval bc`` drives it on the validation sites (for choices
between settings; never the test sites) and finally on the test sites, which share no site with
training or validation. Prints success rate, collisions and mean time to goal per site and pooled.
Measured on 2026-12-15 (13 training sites x 4 drives of 60 s, 20 goals per site), end to end for
2 epochs: sites 1000 / 1001 / 1002 success 0.70 / 0.85 / 0.65 (pooled 44/60 = 0.73, 9 collisions,
9.3 s mean time to goal), the same pooled rate as a frozen random backbone; the 85 % target is not
met. Steps already done in WORK (a recording, a map, the dataset, a checkpoint) are reused.
The default training trains the small backbone end to end at 112 px for 2 epochs (about 15 min
on one thread; the lowest validation loss of the settings tried, though on validation site 500 a
frozen random backbone with a token cache reached a higher success rate, 0.85 vs 0.70). Training
and evaluation run with one CPU thread (``OMP_NUM_THREADS=1``) unless told otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
TOPOMAP = [sys.executable, "-m", "topomap.cli"]
ROBOT = REPO / "data" / "robots" / "sim-husky.yaml"


def _sites(text: str) -> list[int]:
    """'1-3,500' -> [1, 2, 3, 500]."""
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            first, last = (int(x) for x in part.split("-"))
            out.extend(range(first, last + 1))
        elif part.strip():
            out.append(int(part))
    return out


def _run(args: list[str], log: Path, env: dict[str, str]) -> str:
    began = time.perf_counter()
    done = subprocess.run(args, cwd=REPO, capture_output=True, text=True, check=False, env=env)
    log.write_text(done.stdout + done.stderr)
    if done.returncode != 0:
        sys.exit(f"failed ({done.returncode}): {' '.join(args)}\n{done.stderr[-2000:]}")
    print(f"  {' '.join(args[2:5])} ... {time.perf_counter() - began:.0f} s", flush=True)
    return done.stdout


def make_dataset(
    work: Path, sites: list[int], parts: int, minutes: float, size_px: int, env: dict[str, str]
) -> Path:
    """Record, ingest and export the training sites (skipping the steps already done)."""
    db = work / "bc_sim.sqlite"
    dataset = work / f"bc_data{size_px}"
    if (dataset / "info.json").is_file():
        return dataset
    demos = work / "demos"
    demos.mkdir(parents=True, exist_ok=True)
    for site in sites:
        ingested = work / f"site{site}.ingested"
        if ingested.is_file():
            continue
        bags: list[str] = []
        for part in range(parts):
            bag = demos / f"site{site}_part{part}"
            if not (demos / f"{bag.name}.sim.json").is_file():
                shutil.rmtree(bag, ignore_errors=True)
                _run(
                    [
                        *TOPOMAP, "sim", "record", "--site", str(site), "--size", "20x20",
                        "--minutes", str(minutes), "--seed", str(100 * site + part),
                        "--out", str(bag), "--no-picture",
                    ],
                    work / f"record_{site}_{part}.log",
                    env,
                )  # fmt: skip
            bags.append(str(bag))
        _run(
            [
                *TOPOMAP, "ingest", *bags, "--db", str(db), "--robot", str(ROBOT),
                "--site", f"sim-site{site}",
            ],
            work / f"ingest_{site}.log",
            env,
        )  # fmt: skip
        ingested.touch()
    shutil.rmtree(dataset, ignore_errors=True)
    _run(
        [
            *TOPOMAP, "export", "bc-dataset", "--db", str(db), "--out", str(dataset),
            "--image-size-px", str(size_px),
        ],
        work / "export.log",
        env,
    )  # fmt: skip
    return dataset


def evaluate(model: Path, site: int, goals: int, log: Path, env: dict[str, str]) -> dict[str, Any]:
    """``topomap eval bc --json`` on one site."""
    out = _run(
        [
            *TOPOMAP, "eval", "bc", "--model", str(model), "--sim", str(site),
            "--goals", str(goals), "--json",
        ],
        log,
        env,
    )  # fmt: skip
    result: dict[str, Any] = json.loads(out.strip().splitlines()[-1])
    return result


def pooled(results: list[dict[str, Any]], goals: int) -> dict[str, float]:
    """Success rate, collisions and mean time to goal (over successes) over several sites."""
    successes = [round(r["success_rate"] * goals) for r in results]
    total = sum(successes)
    time_sum = sum(r["mean_time_s"] * s for r, s in zip(results, successes, strict=True) if s)
    return {
        "success_rate": total / (goals * len(results)),
        "collisions": float(sum(int(r["collisions"]) for r in results)),
        "mean_time_s": time_sum / total if total else float("nan"),
    }


def main() -> None:
    """Parse the arguments and run the steps."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--train", default="1-13", help="training sites, e.g. 1-13")
    parser.add_argument("--val", default="500", help="validation sites (choices only)")
    parser.add_argument("--test", default="1000-1002", help="unseen test sites")
    parser.add_argument("--parts", type=int, default=4, help="expert drives per training site")
    parser.add_argument("--minutes", type=float, default=1.0, help="length of each drive")
    parser.add_argument("--dataset", type=Path, help="an exported BC dataset to reuse")
    parser.add_argument("--size-px", type=int, default=112)
    parser.add_argument("--goals", type=int, default=20)
    parser.add_argument("--threads", default="1", help="OMP_NUM_THREADS for every step")
    parser.add_argument(
        "--train-args",
        default=(
            "--policy.goal-horizon-steps 40 --policy.no-freeze-backbone --policy.reduce-dims 64 16 "
            "--train.epochs 2 --train.batch-size 32 --train.learning-rate 0.0005"
        ),
        help="extra options of topomap train bc",
    )
    parser.add_argument("--name", default="bc-small", help="run folder under WORK")
    args = parser.parse_args()
    work: Path = args.work.resolve()
    work.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": args.threads, "MKL_NUM_THREADS": args.threads}
    env.setdefault("MUJOCO_GL", "egl")
    dataset = args.dataset.resolve() if args.dataset else None
    if dataset is None:
        dataset = make_dataset(
            work, _sites(args.train), args.parts, args.minutes, args.size_px, env
        )
    model = work / args.name
    began = time.perf_counter()
    _run(
        [
            *TOPOMAP, "train", "bc", "--db", str(work / "bc_sim.sqlite"), "--out",
            str(model), "--dataset", str(dataset), "--policy.image-size-px", str(args.size_px),
            *args.train_args.split(),
        ],
        work / f"train_{args.name}.log",
        env,
    )  # fmt: skip
    print(f"trained {model} in {time.perf_counter() - began:.0f} s", flush=True)
    for group, sites in (("validation", _sites(args.val)), ("test", _sites(args.test))):
        results = []
        for site in sites:
            result = evaluate(model, site, args.goals, work / f"eval_{args.name}_{site}.log", env)
            results.append(result)
            print(
                f"{group} site {site}: success {result['success_rate']:.2f}, collisions "
                f"{result['collisions']}, mean time {result['mean_time_s']:.1f} s",
                flush=True,
            )
        if results:
            summary = pooled(results, args.goals)
            print(f"{group} pooled: {json.dumps(summary)}", flush=True)
            (work / f"{args.name}_{group}.json").write_text(
                json.dumps({"sites": dict(zip(sites, results, strict=True)), "pooled": summary})
            )


if __name__ == "__main__":
    main()
