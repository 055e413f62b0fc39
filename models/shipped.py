"""The trained models that ship in ``data/models/`` and how a command names a model.

``data/models/trav-sim`` (Trav_θ) and ``data/models/bc-sim`` (π_θ) are trained on simulated
sites only (their ``MODEL.md`` cards say how and how well). A command that takes a model
accepts a checkpoint folder, the name of a shipped model (``trav-sim``), or ``shipped`` for
the default one of its kind; :data:`ORACLE` is the simulator's ground-truth stand-in, resolved
by the caller.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from topomap.errors import ConfigError
from topomap.resources import data_file

SHIPPED_MODELS = data_file("models")
"""The folder of the shipped model folders."""
SHIPPED_TRAV = SHIPPED_MODELS / "trav-sim"
SHIPPED_BC = SHIPPED_MODELS / "bc-sim"
ORACLE = "oracle"
"""The name that selects the simulator's ground-truth stand-in instead of a model."""

ModelKind = Literal["trav", "bc"]
_DEFAULT: dict[ModelKind, Path] = {"trav": SHIPPED_TRAV, "bc": SHIPPED_BC}


def feature_cache_root(model: Path) -> Path:
    """Where ``predict trav`` and ``eval trav`` cache a model's features by default.

    ``MODEL/cache`` for a model of one's own; for a shipped model (inside :data:`SHIPPED_MODELS`,
    which may be an installed, read-only package, and whose size the repository budgets) the
    user's cache, ``$XDG_CACHE_HOME/topomap/features/NAME`` (``~/.cache`` without it).
    """
    folder = model.resolve()
    if SHIPPED_MODELS.is_dir() and folder.is_relative_to(SHIPPED_MODELS.resolve()):
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
        return base / "topomap" / "features" / folder.name
    return model / "cache"


def shipped_names() -> list[str]:
    """Names of the model folders in :data:`SHIPPED_MODELS`."""
    if not SHIPPED_MODELS.is_dir():
        return []
    return sorted(p.name for p in SHIPPED_MODELS.iterdir() if (p / "config.json").is_file())


def resolve_model(spec: str, kind: ModelKind) -> Path:
    """The checkpoint folder that ``spec`` names: a folder, a shipped model's name or ``shipped``.

    Raises:
        ConfigError: nothing of that name; the message lists the shipped models.
    """
    if spec == "shipped":
        path = _DEFAULT[kind]
        if not (path / "config.json").is_file():
            raise ConfigError(
                f"the shipped {kind} model {path} is missing (a broken checkout?); rebuild it "
                f"with scripts/rebuild-model {path.name}, or pass a checkpoint folder"
            )
        return path
    given = Path(spec)
    if given.is_dir():
        return given
    if "/" not in spec and (SHIPPED_MODELS / spec / "config.json").is_file():
        return SHIPPED_MODELS / spec
    listed = ", ".join(shipped_names()) or "none"
    raise ConfigError(
        f"--{kind} {spec}: no such checkpoint folder, and no shipped model of that name "
        f"(shipped: {listed}; or '{ORACLE}' for the simulator's ground truth)"
    )
