"""Frontier selection strategies on the same simulated sites: coverage, distance, wall time.

Run by hand, e.g. every strategy on three unseen 1 ha sites for a 2-hour battery::

    PYTHONPATH=. .venv/bin/python benchmarks/eval_selection.py --sites 2001-2003 \\
        --size 100x100 --max-minutes 120 --at 30,60,90,120 --jobs 2

    PYTHONPATH=. .venv/bin/python benchmarks/eval_selection.py --sites 2001 --size 20x20 \\
        --max-minutes 1 --at 0.5            # a quick check that it runs

Each run is :func:`robot.explore_sim.run_sim` with the oracle stand-ins (``trav=None``,
``bc=None``: selection is then the only thing that differs between runs of one site), no MCAP,
into a store in a temporary folder (``--keep DIR`` keeps stores, reports and map pictures).
Prints one row per run and, per selection, the mean ± standard deviation over sites of the
coverage of reachable cells (``report.coverage``), the distance driven, the coverage at the
``--at`` times and the run's wall time; ``--json FILE`` writes them.

Coverage at a time t is ``coverage × occupied(t) / occupied(end)``, with ``occupied(t)`` the
zone cells holding a visited node stamped by t (the map's node stamps, from the run's first
node). It equals the report's definition wherever every occupied cell is reachable in the
ground truth, as all but the odd cell at a hazard's edge are.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from sim_steps import parse_sites

from topomap.config import FrontierConfig
from topomap.frontiers import GridExtent, map_grid
from topomap.planning.heuristic import Selection
from topomap.resources import SIM_ROBOT
from topomap.robot_config import load_robot_config

Row = dict[str, Any]


def coverage_at(
    stamps_ns: np.ndarray, cells: np.ndarray, coverage: float, times_s: list[float]
) -> list[float]:
    """Coverage at each of ``times_s`` from visited nodes' stamps (n,) and zone cells (n, 2)."""
    if len(stamps_ns) == 0:
        return [0.0 for _ in times_s]
    seconds = (stamps_ns - stamps_ns.min()) * 1e-9
    keys, first = np.unique(cells, axis=0, return_inverse=True)
    earliest = np.full(len(keys), np.inf)
    np.minimum.at(earliest, first.reshape(-1), seconds)
    return [coverage * float(np.mean(earliest <= t)) for t in times_s]


def run_one(
    site: int, selection: str, size: str, minutes: float, at_min: list[float], keep: str | None
) -> Row:
    """One oracle run of ``site`` under ``selection``: its numbers as a row."""
    from robot.explore_sim import run_sim
    from topomap.store import Store

    chosen = Selection(selection)
    with tempfile.TemporaryDirectory(prefix="eval-selection-") as scratch:
        folder = Path(keep) / f"s{site}-{selection}" if keep else Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        db = folder / "explore.sqlite"
        began = time.perf_counter()
        run = run_sim(site, db, folder / "out", size=size, selection=chosen, max_minutes=minutes)
        wall_s = time.perf_counter() - began
        zone_cells = json.loads((folder / "out" / "config.json").read_text())["zone_cells"]
        cell_m = load_robot_config(SIM_ROBOT).frontiers.cell_size_m
        frontiers = FrontierConfig(cell_size_m=cell_m, zone_cells=zone_cells)
        with Store.open(db) as store:
            built = store.load_built(store.get_map(run.result.map_name).id)
    report = run.report
    at: list[float] = []
    if built is not None:
        topo = built.topo
        grid = map_grid(topo, frontiers, GridExtent.ZONE)
        visited = topo.visited_mask
        if grid is not None:
            cells = grid.cells_of(topo.positions[visited])
            inside = grid.contains(cells)
            at = coverage_at(
                topo.stamps_ns[visited][inside],
                cells[inside],
                report.coverage,
                [60.0 * t for t in at_min],
            )
    return {
        "site": site,
        "selection": selection,
        "coverage": 100.0 * report.coverage,
        "distance_m": report.distance_m,
        "duration_s": report.duration_s,
        "at": [100.0 * c for c in at],
        "wall_s": wall_s,
        "end": report.end,
    }


def _spread(values: list[float]) -> str:
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return "-"
    sd = statistics.stdev(finite) if len(finite) > 1 else 0.0
    return f"{statistics.fmean(finite):.1f} ± {sd:.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sites", default="2001-2003", help="site seeds, e.g. 2001-2003,2010")
    parser.add_argument("--size", default="100x100", help="site size, metres east x north")
    parser.add_argument("--max-minutes", type=float, default=120.0, help="simulated minutes")
    parser.add_argument(
        "--selection",
        action="append",
        choices=[s.value for s in Selection],
        help="a strategy to run (repeat; default every one)",
    )
    parser.add_argument("--at", default="30,60,90", help="minutes to report coverage at")
    parser.add_argument("--jobs", type=int, default=1, help="runs side by side (processes)")
    parser.add_argument("--keep", type=Path, help="keep each run's store and report here")
    parser.add_argument("--json", type=Path, help="write the rows and the spreads here")
    args = parser.parse_args()
    sites = parse_sites(args.sites)
    selections = args.selection or [s.value for s in Selection]
    at_min = [float(t) for t in args.at.split(",") if t.strip()]
    at_min = [t for t in at_min if t <= args.max_minutes]
    keep = str(args.keep.resolve()) if args.keep else None
    jobs = [(site, sel) for site in sites for sel in selections]
    context = multiprocessing.get_context("spawn")  # MuJoCo and numba in fresh processes
    with ProcessPoolExecutor(max_workers=max(1, args.jobs), mp_context=context) as pool:
        futures = [
            pool.submit(run_one, site, sel, args.size, args.max_minutes, at_min, keep)
            for site, sel in jobs
        ]
        rows: list[Row] = []
        for future in futures:
            rows.append(future.result())
            row = rows[-1]
            print(f"  site {row['site']} {row['selection']} ... {row['wall_s']:.0f} s", flush=True)
    at_names = [f"cov@{t:g}min" for t in at_min]
    names = ["coverage %", "distance m", *at_names, "wall s"]
    print(f"\n{args.size} m, {args.max_minutes:g} simulated min, oracle stand-ins")
    print(f"{'site':>6} {'selection':>10} " + " ".join(f"{n:>12}" for n in names) + "   end")
    for row in rows:
        values = [row["coverage"], row["distance_m"], *row["at"], row["wall_s"]]
        cells = " ".join(f"{v:>12.1f}" for v in values)
        print(f"{row['site']:>6} {row['selection']:>10} {cells}   {row['end']}")
    print(f"\nmean ± sd over {len(sites)} sites:")
    spreads: dict[str, dict[str, str]] = {}
    for sel in selections:
        got = [r for r in rows if r["selection"] == sel]
        spread = {
            "coverage %": _spread([r["coverage"] for r in got]),
            "distance m": _spread([r["distance_m"] for r in got]),
            **{
                name: _spread([r["at"][k] if k < len(r["at"]) else math.nan for r in got])
                for k, name in enumerate(at_names)
            },
            "wall s": _spread([r["wall_s"] for r in got]),
        }
        spreads[sel] = spread
        print(f"{sel:>10}: " + ", ".join(f"{k} {v}" for k, v in spread.items()))
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "spread": spreads}, indent=1) + "\n")


if __name__ == "__main__":
    main()
