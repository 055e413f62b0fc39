"""The explorer on simulated sites: coverage and interventions per 100 m, with their spread.

Run by hand, e.g. the shipped models and the oracle stand-ins on six unseen sites, three noise
seeds each::

    .venv/bin/python benchmarks/eval_explore_sim.py --work runs/explore-test \\
        --sites 2001-2006 --seeds 0,1,2 --config shipped --config oracle --jobs 2

Each run is ``topomap explore --sim SITE --seed SEED --json`` (20 m x 20 m, 30 simulated
minutes at most) with the options of its ``--config``: ``shipped`` (the shipped models and the
default explorer, as ``topomap explore`` runs), ``oracle`` (the ground-truth stand-ins, an
upper bound), ``paper`` (the shipped models with the paper's explorer, ``--paper``),
``NAME=OPTIONS`` for any other (``--config 'thr=--plan-threshold model'``). Runs already in WORK
(their ``report.json``) are reused. Prints one row per run and, per config, the mean and
standard deviation over runs of coverage, interventions per 100 m (total and per cause),
distance and simulated time; writes them to WORK/summary.json.

Sites 301-304 shaped the explorer's failure handling: they are validation sites, for choices.
Report test sites (2001 on) once.

Measured 2026-12-24 (stop 24: the robot looks again on the way, the default since), unseen
sites 2301-2306, noise seeds 0-2, ``--config shipped --config oracle``: shipped 79.3 ± 23.8 %
coverage (4 of 18 runs >= 95 %; site 2303 29-31 %), 3.1 ± 2.1 interventions per 100 m (Trav
1.4, π_θ 1.7), 90 self-stops per run; oracle 96.5 ± 4.3 % (12 of 18), 0.3 ± 0.3. Without
looking again (``--config 'before=--recheck-p 0'``, noise seed 0): 84.4 ± 24.3 %, 8.7 ± 4.5.

Measured 2026-12-24, two runs side by side, unseen sites 2101-2106, noise seeds 0-2,
``--config shipped --config oracle --config paper`` (the explorer that remembers where it was
stopped, the default since that day; the paper's): mean ± sd over the 18 runs of each

=========  ==============  ====================  ==============  ==============  ===========
config     coverage %      interventions/100 m   of which Trav   of which π_θ    distance m
=========  ==============  ====================  ==============  ==============  ===========
shipped    92.3 ± 7.7      8.0 ± 3.8 (7.9)       4.0 ± 2.9       3.9 ± 1.3       319 ± 53
paper      94.7 ± 4.8      16.5 ± 10.5 (18.5)    6.5 ± 6.3       10.0 ± 5.3      418 ± 108
oracle     96.0 ± 4.3      1.0 ± 1.3 (1.1)       0.0             1.0 ± 1.3       292 ± 67
=========  ==============  ====================  ==============  ==============  ===========

9 of 18 shipped runs reached 95 % of the reachable cells, 11 of 18 paper runs, 12 of 18
oracle runs (site 2104 stops at 87-88 % even for the oracle). Validation runs and what each
change did are in ``docs/explore/README.md``.

Measured 2026-12-17 (the paper's explorer, then the default) on the 2-core CPU (two runs side
by side), sites 2001-2006, noise seed 0, the shipped models of that day and the oracle
stand-ins (after their chassis check), ``--config shipped --config oracle``: mean ± sd over
the six runs

=========  ==============  ====================  ==============  ==============  ===========
config     coverage %      interventions/100 m   of which Trav   of which π_θ    distance m
=========  ==============  ====================  ==============  ==============  ===========
shipped    94.5 ± 4.1      18.6 ± 12.4 (21.1)    7.7 ± 7.8       10.9 ± 6.2      384 ± 116
oracle     97.2 ± 2.7      0.3 ± 0.3 (0.34)      0.0             0.3 ± 0.3       293 ± 100
=========  ==============  ====================  ==============  ==============  ===========

(in brackets: pooled over the runs' distance). With the shipped models 2 of 6 runs reached
95 % of the reachable cells (site 2004 hit the 30 min limit at 89.6 % with 207 interventions);
the oracle 5 of 6 (site 2005: 92.7 %, no reachable frontier left).
"""

from __future__ import annotations

import argparse
import json
import shlex
import statistics
import subprocess
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from sim_steps import REPO, TOPOMAP, parse_sites

BUILT_IN = {"shipped": [], "oracle": ["--oracle"], "paper": ["--paper"]}
"""Configs known by name: their extra ``topomap explore`` options."""
KEYS = (
    "coverage", "total", "traversability", "bc", "other", "self_stops", "distance_m", "duration_s",
)  # fmt: skip


def _configs(specs: list[str]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for spec in specs:
        name, _, options = spec.partition("=")
        out[name] = BUILT_IN[name] if not options and name in BUILT_IN else shlex.split(options)
    return out


def _run(work: Path, config: str, options: list[str], site: int, seed: int, minutes: float) -> Path:
    out = work / config / f"s{site}-n{seed}"
    if (out / "report.json").is_file():
        return out
    out.mkdir(parents=True, exist_ok=True)
    began = time.perf_counter()
    done = subprocess.run(
        [
            *TOPOMAP, "explore", "--sim", str(site), "--seed", str(seed),
            "--db", str(out / "explore.sqlite"), "--out", str(out), "--json", "--no-mcap",
            "--max-minutes", str(minutes), *options,
        ],
        cwd=REPO, capture_output=True, text=True, check=False,
    )  # fmt: skip
    (out / "explore.log").write_text(done.stdout + done.stderr)
    if done.returncode != 0:
        raise RuntimeError(f"{config} site {site} seed {seed} failed: {done.stderr[-1500:]}")
    print(f"  {config} site {site} seed {seed} ... {time.perf_counter() - began:.0f} s", flush=True)
    return out


def _row(report: dict[str, Any]) -> dict[str, float]:
    rates = report["interventions_per_100m"]
    return {
        "coverage": 100 * report["coverage"],
        "total": rates["total"],
        "traversability": rates["traversability"],
        "bc": rates["bc"],
        "other": rates["other"],
        "self_stops": float(report.get("self_stops", 0)),
        "distance_m": report["distance_m"],
        "duration_s": report["duration_s"],
    }


def _spread(values: list[float]) -> str:
    mean = statistics.fmean(values)
    sd = statistics.stdev(values) if len(values) > 1 else 0.0
    return f"{mean:.1f} ± {sd:.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--sites", default="301-304", help="site seeds, e.g. 2001-2006")
    parser.add_argument("--seeds", default="0", help="sensor-noise seeds, e.g. 0,1,2")
    parser.add_argument(
        "--config", action="append", default=[], help="shipped, oracle or NAME=OPTIONS (repeat)"
    )
    parser.add_argument("--max-minutes", type=float, default=30.0)
    parser.add_argument("--jobs", type=int, default=1, help="runs side by side")
    args = parser.parse_args()
    configs = _configs(args.config or ["shipped"])
    sites, seeds = parse_sites(args.sites), parse_sites(args.seeds)
    work: Path = args.work.resolve()
    jobs = [(c, o, s, n) for c, o in configs.items() for s in sites for n in seeds]
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        folders = list(
            pool.map(lambda j: _run(work, j[0], j[1], j[2], j[3], args.max_minutes), jobs)
        )
    summary: dict[str, Any] = {}
    header = f"{'config':>10} {'site':>5} {'seed':>4} " + " ".join(f"{k:>14}" for k in KEYS)
    print(header + "   end")
    rows: dict[str, list[dict[str, float]]] = {c: [] for c in configs}
    for (config, _, site, seed), folder in zip(jobs, folders, strict=True):
        report = json.loads((folder / "report.json").read_text())
        row = _row(report)
        rows[config].append(row)
        values = " ".join(f"{row[k]:>14.1f}" for k in KEYS)
        print(f"{config:>10} {site:>5} {seed:>4} {values}   {report['end']}")
    print(
        "\nmean ± standard deviation over runs (coverage %, interventions per 100 m, self-stops"
        " per run, m, s):"
    )
    for config, got in rows.items():
        spread = {k: _spread([r[k] for r in got]) for k in KEYS}
        pooled_distance = sum(r["distance_m"] for r in got)
        pooled_total = sum(r["total"] * r["distance_m"] / 100 for r in got)
        pooled = 100 * pooled_total / pooled_distance if pooled_distance else 0.0
        under = sum(r["coverage"] >= 95.0 for r in got)
        print(
            f"{config:>10}: " + ", ".join(f"{k} {v}" for k, v in spread.items())
            + f"; pooled {pooled:.2f} interventions per 100 m; {under} of {len(got)} runs >= 95 %"
        )  # fmt: skip
        summary[config] = {
            "runs": got,
            "spread": spread,
            "pooled_interventions_per_100m": pooled,
            "runs_at_95": under,
        }
    (work / "summary.json").write_text(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
