"""Shared steps of the simulated evaluations (``eval_trav_sim.py``, ``eval_bc_sim.py``)."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
TOPOMAP = [sys.executable, "-m", "topomap.cli"]
"""The console script, run with this interpreter."""


def parse_sites(text: str) -> list[int]:
    """'31-35,40' -> [31, 32, 33, 34, 35, 40]."""
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            first, last = (int(x) for x in part.split("-"))
            out.extend(range(first, last + 1))
        elif part.strip():
            out.append(int(part))
    return out


def run_step(args: list[str], log: Path, env: dict[str, str] | None = None) -> str:
    """Run one command from the repository root, its output into ``log``; exit on failure.

    Prints the subcommand and its wall time; returns its stdout.
    """
    began = time.perf_counter()
    done = subprocess.run(args, cwd=REPO, capture_output=True, text=True, check=False, env=env)
    log.write_text(done.stdout + done.stderr)
    if done.returncode != 0:
        sys.exit(f"failed ({done.returncode}): {' '.join(args)}\n{done.stderr[-2000:]}")
    words = [a for a in args[len(TOPOMAP) :] if not a.startswith("-")][:2]
    print(f"  {' '.join(words)} ... {time.perf_counter() - began:.0f} s", flush=True)
    return done.stdout
