"""The files that ship with topomap (robot configs, backbones, models, the sample site).

They live in the repository's ``data/`` folder. An installed wheel carries that folder as the
package ``topomap_data`` (``pyproject.toml`` maps ``data/`` onto it); a source checkout, or an
editable install made before that mapping, finds it beside the ``topomap`` package. Defaults
that point into it are built with :func:`data_file`, never from the current folder.
"""

from __future__ import annotations

from importlib.util import find_spec
from pathlib import Path

DATA_PACKAGE = "topomap_data"
"""The importable name of the ``data/`` folder in an installed distribution."""


def data_dir() -> Path:
    """The folder of the shipped files: the ``topomap_data`` package, else ``data/`` beside us.

    The folder is not checked for existence here, so module-level defaults never fail at
    import; a missing file is reported by whoever reads it, with its full path.
    """
    spec = find_spec(DATA_PACKAGE)
    if spec is not None and spec.submodule_search_locations:
        return Path(next(iter(spec.submodule_search_locations)))
    return Path(__file__).resolve().parents[1] / "data"


def data_file(*parts: str) -> Path:
    """A shipped file or folder, e.g. ``data_file("robots", "sim-husky.yaml")``."""
    return data_dir().joinpath(*parts)


SIM_ROBOT = data_file("robots", "sim-husky.yaml")
"""The simulated Husky's robot config, every simulated command's default ``--robot``."""

__all__ = ["DATA_PACKAGE", "SIM_ROBOT", "data_dir", "data_file"]
