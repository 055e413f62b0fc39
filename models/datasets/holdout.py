"""Validation maps held out of the training maps when none are named: whole sites, never edges.

Edges of one map (and maps of one site) share terrain, light and camera, so a validation split
of random edges would flatter the model. When ``train trav`` is given no ``--val-maps`` it
holds out about :data:`HOLDOUT_FRACTION` of the training maps as whole sites (whole maps when
all come from one site), chosen by a seeded permutation so the same maps give the same split.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

HOLDOUT_FRACTION = 0.2
"""Share of the training maps held out for validation (at least one map)."""


@dataclass(frozen=True, slots=True)
class HoldOut:
    """Training maps split into those trained on and those held out for validation."""

    train: tuple[str, ...]
    val: tuple[str, ...]
    """Empty when there was a single map to train on."""
    note: str
    """What was held out and why, for the log and stats.json."""


def hold_out_validation(
    site_of: Mapping[str, str], *, fraction: float = HOLDOUT_FRACTION, seed: int = 0
) -> HoldOut:
    """Hold out whole sites (or, on one site, whole maps) of ``site_of``'s maps for validation.

    Sites are taken in a permutation seeded by ``seed`` while the maps held out stay within
    ``max(1, round(fraction * maps))``; when every site is larger, the smallest is taken. At
    least one site (or map) always remains for training.

    Args:
        site_of: Training map name -> its site.
        fraction: Share of the maps to hold out, in (0, 1).
        seed: Seed of the permutation (the training seed).

    Returns:
        The split; with a single map nothing is held out and ``note`` says so.
    """
    maps = sorted(site_of)
    if len(maps) < 2:
        return HoldOut(
            tuple(maps),
            (),
            f"one training map ({', '.join(maps) or 'none'}): nothing to hold out, so no "
            f"validation; the last epoch is kept and the threshold stays 0.5 (give --val-maps)",
        )
    rng = np.random.default_rng(seed)
    target = max(1, round(fraction * len(maps)))
    per_site = Counter(site_of[m] for m in maps)
    sites = sorted(per_site)
    if len(sites) < 2:
        val = sorted(str(m) for m in rng.permutation(maps)[:target])
        return HoldOut(
            tuple(m for m in maps if m not in val),
            tuple(val),
            f"held out {len(val)} of {len(maps)} maps ({', '.join(val)}) for validation; "
            f"all come from site {sites[0]!r}, so validation is not on an unseen site",
        )
    held: list[str] = []
    for site in (str(s) for s in rng.permutation(sites)):
        if sum(per_site[s] for s in held) + per_site[site] <= target:
            held.append(site)
    if not held:
        held = [min(sites, key=lambda s: per_site[s])]
    val = [m for m in maps if site_of[m] in held]
    return HoldOut(
        tuple(m for m in maps if m not in val),
        tuple(val),
        f"held out site(s) {', '.join(sorted(held))} ({len(val)} of {len(maps)} maps: "
        f"{', '.join(val)}) for validation; they choose the epoch and the threshold",
    )
