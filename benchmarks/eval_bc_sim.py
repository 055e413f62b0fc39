"""π_θ on simulated sites: record expert drives, ingest, export, train, closed loop on unseen sites.

Run by hand (the numbers of issue 7's "must show")::

    # everything from scratch: clean drives of sites 1-13, DART drives of sites 14-30, 68-87
    .venv/bin/python benchmarks/eval_bc_sim.py --work runs/bcsim --train 1-13 \\
        --dart-sites 14-30,68-87 --val 500-502 --test 1000-1002 --goals 20

    # how runs/bc-final was made (as runs/bc-more, then moved): reuse the clean dataset (and
    # the DART drives, the store and the combined dataset in WORK when present)
    .venv/bin/python benchmarks/eval_bc_sim.py --work runs --dataset runs/bc_data112 \\
        --dart-sites 14-30,68-87 --name bc-more --val 500-502 --test 1000-1002 --goals 20

Every training site is driven ``--parts`` times by the simulator's expert (``topomap sim
record``, ``--minutes`` each, three cameras), ingested into one store as map ``sim-site<N>``
(``topomap ingest``) and exported as one 5 Hz BC dataset (``topomap export bc-dataset``). Each
``--dart-sites`` site is driven ``--dart-parts`` times in-process with DART noise
(:func:`record_dart`: the robot executes the expert's command plus correlated noise,
``--dart-noise`` 0.15 m/s, 0.35 rad/s, 1 s, while cmd_vel keeps the clean command), ingested as
``sim-site<N>-dart``; drives with a collision are marked and left out of training; both kinds
are exported together. Then ``topomap train bc`` fits π_θ with its defaults except l = 40 (goals
3-6 m away lie up to 8 s ahead; the paper's default l = 25 stays the config's) (the small backbone
pre-trained on simulator renderings of sites >= 5000, frozen, tokens cached; 112 px; no motion
history; best checkpoint by the validation loss on held-out training episodes), ``topomap eval
bc`` drives it on the validation sites (for choices between settings; never the test sites) and
finally on the test sites, which share no site with training or validation. Prints success rate,
collisions and mean time to goal per site and pooled. Steps already done in WORK (a recording, a
map, the dataset, a checkpoint) are reused; ``--no-train`` evaluates WORK/NAME as it is. Training
and evaluation run with one CPU thread (``OMP_NUM_THREADS=1``) unless told otherwise.

Measured on 2026-12-15 (20 goals per site, 3-6 m, 0.5 m radius, 30 s timeout; success rate
per validation site 500 / 501 / 502 and pooled over the 60 goals):

=========================================================  ====  ====  ====  ======
setting (13 clean training sites x 4 drives of 60 s)        500   501   502  pooled
=========================================================  ====  ====  ====  ======
before: small backbone end to end from random, 2 epochs    0.70     -     -       -
pre-trained backbone frozen, motion history               0.75  0.55  0.35    0.55
pre-trained backbone fine-tuned (backbone lr x 0.1), 2 ep  0.70  0.75  0.45    0.63
+ DART drives of sites 14-30 (3 x 60 s), frozen            0.85  0.90  0.60    0.78
+ DART, frozen, no motion history (bc-final, defaults)     0.80  0.90  0.85    0.85
the same + DART drives of sites 1-5 as well (bc-dart2)     0.95  0.95  0.55    0.82
=========================================================  ====  ====  ====  ======

(bc-dart2: ``--dart-sites 1-5,14-30 --test '' --name bc-dart2``; not kept, lower pooled.)

bc-final on the test sites 1000 / 1001 / 1002: success 0.95 / 0.85 / 0.70, collisions 0 / 1 / 4,
mean time to goal 6.5 / 10.8 / 10.6 s; pooled 50/60 = 0.83, 5 collisions, 9.1 s: short of the
85 % target by one goal. Before (end to end from a random backbone, clean drives only) the test
sites gave 0.70 / 0.85 / 0.65 (pooled 44/60 = 0.73, 9 collisions, 9.3 s).
Control-step latency of bc-final (``benchmarks/bench_bc.py --steps 20 --model runs/bc-final``,
one thread, load average about 7 on the 2 cores): p50 10.4 ms, p95 13.7 ms in fp32 (bf16 11.1 /
17.5 ms), under the 100 ms target. Remaining failures: timeouts with the robot stalled 0.7-1 m
from the goal (it passes the goal with a lateral offset and does not turn back) and collisions
2-4 s into a trial. Site-to-site spread is large (site 502: 0.35-0.85), so 20 goals on 3 sites
separate settings only roughly. (That bc-final is now ``runs/bc-final-s2``.)

**Paired trials** (from commit 388450d on): the robot's sensor noise draws from a generator of
its own, so a site's 20 starts and goals are the same for every policy (before, a trial's noise
draws shifted the next trials' starts, and the numbers above compare policies on different
trials). ``--trials-out`` / ``WORK/eval_NAME_SITE.json`` keep every trial. Validation, success
per site and pooled (collisions, mean time to goal over successes):

=========================================================  ====  ====  ====  ===============
setting (on the paired trials)                               500   501   502  pooled, col, t
=========================================================  ====  ====  ====  ===============
bc-final-s2 (the bc-final above, re-run)                    0.85  0.95  0.75  0.85, 9, 8.1 s
+ DART of 68-87, l = 60, goals >= 0.5 m (bc-l60)            0.85  0.90  0.70  0.82, 6, 8.5 s
the same + detour goals drawn 4x as often (bc-detour)       0.65  0.75  0.70  0.70, 6, 8.7 s
+ DART of 68-87, bc-final-s2's settings (bc-more, kept)     0.85  0.95  0.75  0.85, 6, 7.4 s
=========================================================  ====  ====  ====  ===============

("DART of 68-87": 3 DART drives of 60 s on each of 20 new sites 68-87, on top of 14-30; goals
>= 0.5 m: ``--train.min-goal-m 0.5``; detour goals: ``--train.detour-weight 3``.)

Commands: ``--dataset runs/bc_data112 --dart-sites 14-30,68-87 --val 500-502 --test ''`` with
``--name bc-l60 --goal-horizon-steps 60 --train-args '--train.min-goal-m 0.5'``, ``--name
bc-detour --goal-horizon-steps 60 --train-args '--train.min-goal-m 0.5 --train.detour-weight
3'`` and ``--name bc-more``; bc-final-s2 with ``--dart-sites '' --no-train --name
bc-final-s2 --test ''``. Recording the 60 new DART drives (``--dart-sites 14-30,68-87``, 4 of
111 DART drives collided and are left out) took 20 min, the export of 49,011 frames 2.5 min,
training 5.5-7 min, each validation site about a minute.

Failure analysis (the trials files): of bc-final-s2's 60 validation trials, the 8 whose safe
route is over 1.1 times the straight line to the goal all failed, and 1 of the other 52: the
policy turns toward the goal at once and hits the log or trunk between (replayed step by step:
collisions 2-4 s in, the robot 0.6-0.7 m from the obstacle's centre line, still turning toward
the goal). bc-more fails on exactly the same 9 trials. Neither a longer goal horizon (l = 60,
so that 21 % instead of 8 % of the hindsight goals 3 m or further lie behind a bend) nor drawing
such detour goals more often taught the detours; drawing them more often made the policy wander
(timeouts). The remaining failures are these detour goals, up to 4.8 times the straight line
(a 28.8 m route to a goal 5.9 m away): the evaluation draws its goals from the safe route
planner, while issue 7 asks for goals "along ground-truth-traversable edges". ``--eval-args=
--straight-edges`` draws only goals whose straight segment from the start is ground-truth
traversable (a map edge): validation bc-final-s2 1.00 / 1.00 / 0.95 (0.98, 0 collisions), bc-more
1.00 / 1.00 / 1.00 (1.00, 0 collisions, 7.3 s).

Kept: bc-more (ties bc-final-s2 on validation success with the same failures, fewer collisions
and faster, with DART drives of 37 sites instead of 17), now ``runs/bc-final`` (swapped in
atomically; defaults of this script now ``--dart-sites 14-30,68-87``). Test sites 1000 / 1001 /
1002, once, paired trials (``--dart-sites '' --no-train --name bc-final --val '' --test
1000-1002``): success 0.90 / 0.90 / 0.95, collisions 1 / 2 / 0, mean time to goal 7.5 / 9.5 /
7.5 s; pooled 55/60 = 0.92, 3 collisions, 8.2 s: the 85 % target is met. 9 of the 60 test
trials are detours (route over 1.1 x straight), 5 of them reached; 4 of the 5 failures are
detours. With ``--eval-args=--straight-edges``: 1.00 / 1.00 / 0.95, 0 collisions, 7.0 / 9.6 / 7.6
s; pooled 59/60 = 0.98, 8.1 s.
For context only (run after the choice, which it did not inform): bc-final-s2 on the same
paired test trials gives 0.90 / 0.70 / 1.00, collisions 1 / 5 / 0 (pooled 52/60 = 0.87, 6
collisions, 9.2 s; ``--name bc-final-s2 --val '' --test 1000-1002``), so part of the step from
the 0.83 above is the other trial draw, and the kept model adds 3 goals and halves the
collisions on the same trials.
Control-step latency of the kept bc-final (``benchmarks/bench_bc.py --steps 20 --model
runs/bc-final``, one thread, load average about 6 on the 2 cores): p50 4.3 ms, p95 8.4 ms in
fp32 (bf16 5.7 / 8.4 ms), under the 100 ms target.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
from sim_steps import REPO, TOPOMAP, parse_sites, run_step

ROBOT = REPO / "data" / "robots" / "sim-husky.yaml"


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
                run_step(
                    [
                        *TOPOMAP, "sim", "record", "--site", str(site), "--size", "20x20",
                        "--minutes", str(minutes), "--seed", str(100 * site + part),
                        "--out", str(bag), "--no-picture",
                    ],
                    work / f"record_{site}_{part}.log",
                    env,
                )  # fmt: skip
            bags.append(str(bag))
        run_step(
            [
                *TOPOMAP, "ingest", *bags, "--db", str(db), "--robot", str(ROBOT),
                "--site", f"sim-site{site}",
            ],
            work / f"ingest_{site}.log",
            env,
        )  # fmt: skip
        ingested.touch()
    shutil.rmtree(dataset, ignore_errors=True)
    run_step(
        [
            *TOPOMAP, "export", "bc-dataset", "--db", str(db), "--out", str(dataset),
            "--image-size-px", str(size_px),
        ],
        work / "export.log",
        env,
    )  # fmt: skip
    return dataset


def record_dart(
    work: Path,
    sites: list[int],
    parts: int,
    minutes: float,
    noise: tuple[float, float, float],
    env: dict[str, str],
) -> tuple[list[str], Path]:
    """Expert drives with DART noise, recorded in-process and ingested as maps ``sim-site<N>-dart``.

    The robot executes the expert's command plus correlated noise ``noise`` = (sigma_v m/s,
    sigma_omega rad/s, tau s) while cmd_vel records the clean command (``RecordConfig``'s
    ``action_noise_*``). Drive ``k`` of site ``N`` uses driver seed ``100 N + 50 + k``, apart
    from the clean drives' ``100 N + k``. A drive in which the robot collided (the noise can pin
    it against a trunk for a while) is marked, so that the export flags its episode and training
    leaves it out. Returns the map names and the marks file (``WORK/dart_marks.json``).
    """
    os.environ.setdefault("MUJOCO_GL", env.get("MUJOCO_GL", "egl"))  # read on MuJoCo's import
    from robot.sim.record import RecordConfig, record_site
    from robot.sim.site import SiteConfig
    from topomap.robot_config import load_robot_config

    robot = load_robot_config(ROBOT)
    demos = work / "demos_dart"
    demos.mkdir(parents=True, exist_ok=True)
    sigma_v, sigma_omega, tau = noise
    names: list[str] = []
    marks: list[dict[str, object]] = []
    for site in sites:
        name = f"sim-site{site}-dart"
        names.append(name)
        bags: list[str] = []
        for part in range(parts):
            bag = demos / f"site{site}_part{part}"
            bags.append(str(bag))
            sidecar = demos / f"{bag.name}.sim.json"
            if not sidecar.is_file():
                shutil.rmtree(bag, ignore_errors=True)
                began = time.perf_counter()
                config = RecordConfig(
                    duration_s=60.0 * minutes, seed=100 * site + 50 + part,
                    action_noise_v_mps=sigma_v, action_noise_omega_radps=sigma_omega,
                    action_noise_tau_s=tau,
                )  # fmt: skip
                summary = record_site(
                    site, robot, bag, config, SiteConfig(size_x_m=20.0, size_y_m=20.0)
                )
                print(
                    f"  DART drive site {site} part {part}: {summary.distance_m:.0f} m, "
                    f"{summary.collisions} collisions, {summary.unsafe_ticks} unsafe ticks ... "
                    f"{time.perf_counter() - began:.0f} s",
                    flush=True,
                )
            if json.loads(sidecar.read_text())["collisions"]:
                stamps = np.load(demos / f"{bag.name}.truth.npz")["stamps_ns"]
                marks.append(
                    {"recording_path": str(bag), "stamp_ns": int(stamps[1]), "kind": "collision"}
                )
        ingested = work / f"{name}.ingested"
        if ingested.is_file():
            continue
        run_step(
            [
                *TOPOMAP, "ingest", *bags, "--db", str(work / "bc_sim.sqlite"), "--robot",
                str(ROBOT), "--site", f"sim-site{site}", "--map", name,
            ],
            work / f"ingest_{name}.log",
            env,
        )  # fmt: skip
        ingested.touch()
    marks_path = work / "dart_marks.json"
    marks_path.write_text(json.dumps(marks, indent=1))
    print(f"  {len(marks)} of {len(sites) * parts} DART drives collided: marked", flush=True)
    return names, marks_path


def export_dataset(
    work: Path, maps: list[str], out: Path, size_px: int, marks: Path, env: dict[str, str]
) -> Path:
    """``topomap export bc-dataset`` of ``maps`` into ``out`` (kept when already written)."""
    if (out / "info.json").is_file():
        return out
    shutil.rmtree(out, ignore_errors=True)
    run_step(
        [
            *TOPOMAP, "export", "bc-dataset", "--db", str(work / "bc_sim.sqlite"), "--out",
            str(out), "--maps", ",".join(maps), "--image-size-px", str(size_px),
            "--marks", str(marks),
        ],
        work / f"export_{out.name}.log",
        env,
    )  # fmt: skip
    return out


def evaluate(
    model: Path, site: int, goals: int, log: Path, env: dict[str, str], extra: list[str]
) -> dict[str, Any]:
    """``topomap eval bc --json`` on one site (its trials into ``log`` with suffix .json)."""
    out = run_step(
        [
            *TOPOMAP, "eval", "bc", "--model", str(model), "--sim", str(site),
            "--goals", str(goals), "--json", "--trials-out", str(log.with_suffix(".json")),
            *extra,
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
    parser.add_argument(
        "--goal-horizon-steps", type=int, default=40, help="l of the trained policy (steps)"
    )
    parser.add_argument("--threads", default="1", help="OMP_NUM_THREADS for every step")
    parser.add_argument(
        "--train-args",
        default="",
        help="extra options of topomap train bc (default: its defaults, the best settings)",
    )
    parser.add_argument(
        "--eval-args", default="", help="extra options of topomap eval bc (default: none)"
    )
    parser.add_argument("--name", default="bc-final", help="run folder under WORK")
    parser.add_argument(
        "--dart-sites", default="14-30,68-87", help="sites driven with DART noise ('' for none)"
    )
    parser.add_argument("--dart-parts", type=int, default=3, help="noisy drives per DART site")
    parser.add_argument(
        "--dart-noise", type=float, nargs=3, default=(0.15, 0.35, 1.0),
        metavar=("SIGMA_V", "SIGMA_OMEGA", "TAU_S"),
        help="DART noise on the executed command: m/s, rad/s, correlation time s",
    )  # fmt: skip
    parser.add_argument(
        "--no-train", action="store_true", help="evaluate WORK/NAME as it is, without training"
    )
    args = parser.parse_args()
    work: Path = args.work.resolve()
    work.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": args.threads, "MKL_NUM_THREADS": args.threads}
    env.setdefault("MUJOCO_GL", "egl")
    dataset = args.dataset.resolve() if args.dataset else None
    if dataset is None:
        dataset = make_dataset(
            work, parse_sites(args.train), args.parts, args.minutes, args.size_px, env
        )
    if args.dart_sites:
        dart, marks = record_dart(
            work, parse_sites(args.dart_sites), args.dart_parts, args.minutes, args.dart_noise, env
        )
        clean = json.loads((dataset / "info.json").read_text())["maps"]
        dataset = export_dataset(
            work, [*clean, *dart], work / f"{dataset.name}_dart{args.dart_sites}", args.size_px,
            marks, env,
        )  # fmt: skip
    model = work / args.name
    tag = args.name.replace("/", "-")  # e.g. --name bc-x/epochs/02 with --no-train
    began = time.perf_counter()
    if not args.no_train:
        run_step(
            [
                *TOPOMAP, "train", "bc", "--db", str(work / "bc_sim.sqlite"), "--out",
                str(model), "--dataset", str(dataset), "--policy.image-size-px",
                str(args.size_px), "--policy.goal-horizon-steps", str(args.goal_horizon_steps),
                *args.train_args.split(),
            ],
            work / f"train_{args.name}.log",
            env,
        )  # fmt: skip
        print(f"trained {model} in {time.perf_counter() - began:.0f} s", flush=True)
    for group, sites in (("validation", parse_sites(args.val)), ("test", parse_sites(args.test))):
        results = []
        for site in sites:
            log = work / f"eval_{tag}_{site}.log"
            result = evaluate(model, site, args.goals, log, env, args.eval_args.split())
            results.append(result)
            print(
                f"{group} site {site}: success {result['success_rate']:.2f}, collisions "
                f"{result['collisions']}, mean time {result['mean_time_s']:.1f} s",
                flush=True,
            )
        if results:
            summary = pooled(results, args.goals)
            print(f"{group} pooled: {json.dumps(summary)}", flush=True)
            (work / f"{tag}_{group}.json").write_text(
                json.dumps({"sites": dict(zip(sites, results, strict=True)), "pooled": summary})
            )


if __name__ == "__main__":
    main()
