"""The ``topomap`` console script: the core's subcommands plus those other packages register.

Subcommands come from this module and from the ``topomap.commands`` entry-point group (the
labeling app, models and robot packages register theirs there), so the core never imports
them. A name with a dot in the group (``train.trav``) becomes a two-word command
(``topomap train trav``).
"""

from __future__ import annotations

import json
import logging
import os
import sys
from collections.abc import Callable, Sequence
from functools import partial
from importlib import import_module
from importlib.metadata import entry_points
from typing import Annotated

import tyro

from topomap.errors import TopomapError

logger = logging.getLogger(__name__)

Command = Callable[..., object]


def stats(
    db: str,
    map: str | None = None,
    json_output: Annotated[bool, tyro.conf.arg(name="json")] = False,
) -> None:
    """Print per map: nodes, frontier nodes, edges by kind and state, labels, predictions.

    Examples:
        topomap stats --db runs/forest.sqlite
        topomap stats --db runs/forest.sqlite --map site-a --json

    Args:
        db: The store (SQLite path or database URL).
        map: Only this map (default: every map).
        json_output: Print one JSON object (map name -> stats) instead of tables.
    """
    from topomap.store.store import Store

    with Store.open(db, create=False) as store:
        maps = [store.get_map(map)] if map is not None else store.list_maps()
        all_stats = [store.stats(m.id) for m in maps]
    if json_output:
        print(json.dumps({s.map: s.to_dict() for s in all_stats}, indent=2))
        return
    if not all_stats:
        print(f"{store.target}: no maps")
    for s in all_stats:
        print(f"map {s.map!r} (site {s.site!r}): {s.recordings} recordings")
        print(f"  nodes: {s.nodes} visited, {s.frontier_nodes} frontier")
        for kind, per_state in s.edges.items():
            parts = ", ".join(f"{state} {count}" for state, count in per_state.items())
            print(f"  {kind} edges: {sum(per_state.values())} ({parts})")
        for annotator, per_state in s.labels.items():
            parts = ", ".join(f"{state} {count}" for state, count in per_state.items())
            print(f"  labels by {annotator}: {sum(per_state.values())} ({parts})")
        for model, count in s.predictions.items():
            print(f"  predictions by {model}: {count} edges")


_CORE_COMMANDS = {
    "ingest": "topomap.ingest.command:ingest",
    "stats": "topomap.cli:stats",
    "export.geojson": "topomap.store.commands:export_geojson",
    "import.folder": "topomap.store.commands:import_folder",
    "db.upgrade": "topomap.store.commands:db_upgrade",
    "models": "topomap.store.commands:list_models",
    "repair-mcap": "topomap.ingest.repair:repair_mcap",
    "demo": "topomap.demo:demo",
}
"""The core's subcommands, as ``module:function`` loaded only when needed."""

DEPRECATED_NAMES = {
    "import-folder": "import.folder",
    "import-labels": "import.labels",
    "db-upgrade": "db.upgrade",
}
"""Old spellings -> their two-word commands; they keep working, with a warning, for one release."""


def _load(target: str) -> Command:
    module_name, _, attribute = target.partition(":")
    command: Command = getattr(import_module(module_name), attribute)
    return command


def _commands() -> dict[str, Callable[[], Command]]:
    """Command name -> loader of its function (core first, then the entry-point group)."""
    found: dict[str, Callable[[], Command]] = {
        name: partial(_load, target) for name, target in _CORE_COMMANDS.items()
    }
    for ep in entry_points(group="topomap.commands"):
        found[ep.name] = ep.load
    return found


def _summary(command: Command) -> str:
    doc = (command.__doc__ or "").strip()
    return doc.splitlines()[0] if doc else ""


def _usage(commands: dict[str, Callable[[], Command]]) -> str:
    lines = [
        "usage: topomap [-v] COMMAND [ARGS...]",
        "",
        "Traversability-aware topological mapping for off-trail ground robots.",
        "Run `topomap COMMAND --help` for the options of one command.",
        "",
        "commands:",
    ]
    width = max(len(name) for name in commands) + 2
    for name in sorted(commands):
        lines.append(f"  {name.replace('.', ' '):<{width}}{_summary(commands[name]())}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the console script; returns the exit status (2 for bad input)."""
    args = list(sys.argv[1:] if argv is None else argv)
    level = logging.INFO
    while args and args[0] in ("-v", "--verbose", "-q", "--quiet"):
        level = logging.DEBUG if args.pop(0) in ("-v", "--verbose") else logging.WARNING
    logging.basicConfig(
        level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr
    )
    logging.getLogger("alembic").setLevel(max(level, logging.WARNING))
    commands = _commands()
    if not args or args[0] in ("-h", "--help", "help"):
        print(_usage(commands))
        return 0 if args else 2
    name = args[0]
    rest = args[1:]
    if name in DEPRECATED_NAMES:
        name = DEPRECATED_NAMES[name]
        print(
            f"topomap {args[0]} is deprecated and goes in the next release; "
            f"use `topomap {name.replace('.', ' ')}`",
            file=sys.stderr,
        )
    if len(args) > 1 and f"{args[0]}.{args[1]}" in commands:
        name, rest = f"{args[0]}.{args[1]}", args[2:]
    if name not in commands:
        groups = sorted({n.split(".")[0] for n in commands if "." in n})
        if name in groups:
            subs = sorted(n.split(".", 1)[1] for n in commands if n.startswith(f"{name}."))
            print(f"topomap {name}: choose one of {subs}", file=sys.stderr)
        else:
            print(f"topomap: unknown command {name!r}\n\n{_usage(commands)}", file=sys.stderr)
        return 2
    try:
        tyro.cli(commands[name](), args=rest, prog=f"topomap {name.replace('.', ' ')}")
    except TopomapError as err:
        logger.error("%s", err)
        return 2
    except KeyboardInterrupt:
        logger.error("interrupted")
        return 130
    except BrokenPipeError:  # `topomap ... --help | head`: the reader left; no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
