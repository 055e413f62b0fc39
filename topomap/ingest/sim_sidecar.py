"""The simulator's ``*.sim.json`` sidecar beside a recording: which site the drive was on.

``topomap sim record --out X`` writes ``X.sim.json`` next to the recording ``X`` (a bag folder
or a .bag file). Its ``site`` field (``sim-SEED-WxH``, as ``topomap sim label`` parses it) names
the map's site when ``topomap ingest`` is not given ``--site``. The file is read as plain JSON,
so the core stays free of the simulator.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path

from topomap.errors import ConfigError, RecordingError

logger = logging.getLogger(__name__)

SIM_SIDECAR_SUFFIX = ".sim.json"


def sim_sidecar_path(recording: Path) -> Path:
    """Where the simulator writes the sidecar of ``recording``: ``RECORDING.sim.json``."""
    return recording.parent / f"{recording.name}{SIM_SIDECAR_SUFFIX}"


def find_sim_sidecar(recording: Path) -> Path | None:
    """The sidecar of ``recording``, or of the ROS 2 bag folder holding it; None if none."""
    candidates = [sim_sidecar_path(recording)]
    if recording.is_file() and (recording.parent / "metadata.yaml").is_file():
        candidates.append(sim_sidecar_path(recording.parent))  # the .mcap inside a bag folder
    return next((path for path in candidates if path.is_file()), None)


def load_sim_site_name(sidecar: Path) -> str:
    """The ``site`` field of a sidecar.

    Raises:
        RecordingError: the file is not JSON or has no ``site`` string.
    """
    try:
        data = json.loads(sidecar.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise RecordingError(sidecar, f"simulator sidecar cannot be read: {err}") from err
    site = data.get("site") if isinstance(data, dict) else None
    if not isinstance(site, str) or not site:
        raise RecordingError(
            sidecar, f"simulator sidecar has no 'site' name (found {site!r}); pass --site"
        )
    return site


def sim_site_of(recordings: Sequence[Path]) -> str | None:
    """The simulated site the recordings' sidecars name; None when none has a sidecar.

    Raises:
        RecordingError: a sidecar cannot be read.
        ConfigError: the sidecars name different sites.
    """
    found = {
        sidecar: load_sim_site_name(sidecar)
        for sidecar in (find_sim_sidecar(path) for path in recordings)
        if sidecar is not None
    }
    sites = sorted(set(found.values()))
    if len(sites) > 1:
        listed = ", ".join(f"{path} -> {site!r}" for path, site in found.items())
        raise ConfigError(
            f"the recordings are of different simulated sites ({listed}); ingest each site "
            f"into its own map, or pass --site"
        )
    if not sites:
        return None
    logger.info("site %r from %s", sites[0], ", ".join(str(path) for path in found))
    return sites[0]


__all__ = [
    "SIM_SIDECAR_SUFFIX",
    "find_sim_sidecar",
    "load_sim_site_name",
    "sim_sidecar_path",
    "sim_site_of",
]
