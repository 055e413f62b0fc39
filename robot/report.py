"""The report of an exploration run (paper Sec. VI): coverage, distance, time, interventions.

Coverage counts λ cells of the R x R zone: a cell is *reachable* when the ground truth has a
vertex in it that the robot's centre can reach on safe ground from the start, and *visited*
when the map has a visited node in it. Interventions are put in the paper's classes: a
``traversability`` false positive (the edge was predicted traversable but the truth says it is
not), ``bc`` (the edge was traversable, π_θ failed to drive it) and ``other`` (no edge was being
driven). Without ground truth, a predicted edge counts as ``traversability`` and a driven one
as ``bc``.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
from scipy.ndimage import label

from robot.explorer import RunResult
from robot.sim.oracle import map_to_site
from robot.sim.site import Site
from robot.sim.truth import TruthGrid
from topomap import palette
from topomap.config import FrontierConfig
from topomap.frontiers import FrontierGrid, GridExtent, active_frontier_nodes
from topomap.model import EdgeKind, TopoMap
from topomap.palette import hex_colour

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]

CAUSES = ("traversability", "bc", "other")


@dataclass(frozen=True, slots=True)
class Coverage:
    """Reachable and visited λ cells of the zone."""

    reachable_cells: int
    visited_cells: int
    """Reachable cells holding a visited node."""
    reachable: IndexArray
    """(c, 2) the reachable cells."""
    centre_reachable_cells: int = 0
    """Reachable cells whose centre (where the frontier node sits) is reachable too."""
    centre_visited_cells: int = 0

    @property
    def centre_coverage(self) -> float:
        """Visited over centre-reachable cells: the cells the frontier method can target."""
        if not self.centre_reachable_cells:
            return 1.0
        return self.centre_visited_cells / self.centre_reachable_cells

    @property
    def coverage(self) -> float:
        """Visited over reachable cells (1 when nothing is reachable)."""
        return self.visited_cells / self.reachable_cells if self.reachable_cells else 1.0


def truth_coverage(
    topo: TopoMap,
    frontiers: FrontierConfig,
    site: Site,
    truth: TruthGrid,
    positions_site: FloatArray,
) -> Coverage:
    """Coverage of ``topo`` against the site's ground truth.

    Args:
        topo: the explored map.
        frontiers: λ and R of the run.
        site: the site.
        truth: its ground truth.
        positions_site: (N, 3) the map's node positions in the site frame.
    """
    visited = np.flatnonzero(topo.visited_mask)
    if len(visited) == 0:
        return Coverage(0, 0, np.zeros((0, 2), np.int64))
    grid_site = FrontierGrid.around(positions_site[visited[0], :2], frontiers, GridExtent.ZONE)
    components, _ = label(truth.traversable, structure=np.ones((3, 3), dtype=bool))
    rc = truth.cell_of(positions_site[visited[:1], :2])[0]
    start_label = int(components[rc[0], rc[1]])
    if start_label == 0:  # the first node sits within GPS noise of a hazard: take the nearest
        rows, cols = np.nonzero(components)
        k = int(np.argmin((rows - rc[0]) ** 2 + (cols - rc[1]) ** 2))
        start_label = int(components[rows[k], cols[k]])
    gx, gy = site.grid_xy()
    ok = components == start_label
    cells = grid_site.cells_of(np.stack([gx[ok], gy[ok]], axis=1))
    cells = np.unique(cells[grid_site.contains(cells)], axis=0)
    occupied = grid_site.cells_of(positions_site[visited, :2])
    keys = {(int(i), int(j)) for i, j in occupied}
    is_hit = np.array([(int(i), int(j)) in keys for i, j in cells], dtype=bool)
    centres = truth.cell_of(grid_site.centres_of(cells))
    is_centre_ok = components[centres[:, 0], centres[:, 1]] == start_label
    return Coverage(
        reachable_cells=len(cells),
        visited_cells=int(is_hit.sum()),
        reachable=cells.astype(np.int64),
        centre_reachable_cells=int(is_centre_ok.sum()),
        centre_visited_cells=int((is_hit & is_centre_ok).sum()),
    )


def classify_interventions(
    result: RunResult, is_truly_traversable: Callable[[int], bool] | None = None
) -> dict[str, int]:
    """Interventions per cause (:data:`CAUSES`); ``is_truly_traversable(edge)`` from the truth."""
    counts = dict.fromkeys(CAUSES, 0)
    for record in result.interventions:
        if record.edge is None:
            counts["other"] += 1
        elif is_truly_traversable is not None:
            counts["bc" if is_truly_traversable(record.edge) else "traversability"] += 1
        else:
            counts["bc" if record.is_driven_edge else "traversability"] += 1
    return counts


@dataclass(frozen=True, slots=True)
class RunReport:
    """The numbers of one run, as ``--json`` writes them."""

    map: str
    selection: str
    end: str
    coverage: float
    reachable_cells: int
    visited_cells: int
    centre_coverage: float
    """Coverage of the cells whose centre is reachable (frontier nodes sit at centres)."""
    centre_reachable_cells: int
    area_m2: float
    """The zone's area: R x R cells of λ x λ."""
    cell_area_m2: float
    distance_m: float
    duration_s: float
    turned_rad: float
    nodes: int
    replans: int
    goal_timeouts: int
    safety_stops: int
    interventions: dict[str, int]
    intervention_log: tuple[tuple[float, str, int | None], ...]
    """(time s, cause text, edge) of each intervention."""
    frontier_retries: int = 0
    """Candidate frontier nodes added for cells whose frontier node could not be reached."""
    self_stops: int = 0
    """Times the robot stopped itself before an edge Trav_θ, looking again, called untraversable."""
    models: tuple[tuple[str, str], ...] = ()
    """(role, model) of the run: ``("trav", "data/models/trav-sim")``, ``("bc", "oracle")``."""
    tick_ms: tuple[tuple[str, float], ...] = ()
    """Explorer work per tick (see :attr:`robot.run_result.RunResult.tick_s`): ``p50``, ``p99``,
    ``max``, ``node_p50``/``node_p99`` over the ticks that added a node, and ``map_p50``,
    ``map_p99``, ``map_max`` without the time in the models (what grows with the map)."""
    peak_rss_mb: float = 0.0
    """Peak resident memory of the process at the run's end."""

    @property
    def total_interventions(self) -> int:
        """Interventions of every cause."""
        return sum(self.interventions.values())

    @property
    def interventions_per_100m(self) -> dict[str, float]:
        """Interventions per 100 m driven, per cause and ``"total"`` (0 when nothing was driven)."""
        scale = 100.0 / self.distance_m if self.distance_m > 0 else 0.0
        rates = {cause: count * scale for cause, count in self.interventions.items()}
        rates["total"] = self.total_interventions * scale
        return rates

    @property
    def mean_distance_between_interventions_m(self) -> float | None:
        """Distance driven per intervention; None without interventions."""
        n = self.total_interventions
        return self.distance_m / n if n else None

    @property
    def is_upper_bound(self) -> bool:
        """A ground-truth stand-in drove or scored edges: the run bounds the method from above."""
        return any(model == "oracle" for _, model in self.models)

    def to_dict(self) -> dict[str, object]:
        """A JSON-ready dictionary."""
        return {
            "map": self.map,
            "selection": self.selection,
            "end": self.end,
            "coverage": round(self.coverage, 4),
            "reachable_cells": self.reachable_cells,
            "visited_cells": self.visited_cells,
            "centre_coverage": round(self.centre_coverage, 4),
            "centre_reachable_cells": self.centre_reachable_cells,
            "area_m2": self.area_m2,
            "cell_area_m2": self.cell_area_m2,
            "distance_m": round(self.distance_m, 2),
            "duration_s": round(self.duration_s, 1),
            "turned_rad": round(self.turned_rad, 2),
            "nodes": self.nodes,
            "replans": self.replans,
            "goal_timeouts": self.goal_timeouts,
            "safety_stops": self.safety_stops,
            "interventions": dict(self.interventions),
            "interventions_per_100m": {
                k: round(v, 2) for k, v in self.interventions_per_100m.items()
            },
            "mean_distance_between_interventions_m": _rounded(
                self.mean_distance_between_interventions_m
            ),
            "models": dict(self.models),
            "is_upper_bound": self.is_upper_bound,
            "intervention_log": [list(row) for row in self.intervention_log],
            "frontier_retries": self.frontier_retries,
            "self_stops": self.self_stops,
            "tick_ms": {k: round(v, 2) for k, v in self.tick_ms},
            "peak_rss_mb": round(self.peak_rss_mb, 1),
        }

    def to_text(self) -> str:
        """A few human-readable lines."""
        causes = ", ".join(f"{k} {v}" for k, v in self.interventions.items())
        rates = self.interventions_per_100m
        per_cause = ", ".join(f"{k} {rates[k]:.1f}" for k in self.interventions)
        between = self.mean_distance_between_interventions_m
        models = ", ".join(f"{role} {model}" for role, model in self.models)
        bound = " (ground-truth stand-ins: an upper bound)" if self.is_upper_bound else ""
        return "\n".join(
            [
                f"map {self.map} ({self.selection} selection): {self.end}",
                *([f"  models: {models}{bound}"] if models else []),
                f"  zone {self.area_m2:g} m²: coverage {100 * self.coverage:.1f} % "
                f"({self.visited_cells} of {self.reachable_cells} reachable "
                f"{self.cell_area_m2:g} m² cells; "
                f"{100 * self.centre_coverage:.1f} % of the {self.centre_reachable_cells} "
                "whose centre is reachable)",
                f"  distance {self.distance_m:.1f} m, time {self.duration_s:.0f} s, turning "
                f"{math.degrees(self.turned_rad):.0f} deg, {self.nodes} nodes, "
                f"{self.replans} replans, {self.frontier_retries} frontier retries",
                f"  interventions {self.total_interventions} ({causes}); goal timeouts "
                f"{self.goal_timeouts}; self-stops {self.self_stops}; safety stops "
                f"{self.safety_stops}",
                f"  interventions per 100 m {rates['total']:.1f} ({per_cause}); "
                + (
                    f"one every {between:.1f} m driven"
                    if between is not None
                    else "none over the run"
                ),
                *([self._tick_line()] if self.tick_ms else []),
            ]
        )

    def _tick_line(self) -> str:
        ticks = dict(self.tick_ms)
        return (
            f"  tick p50 {ticks['p50']:.1f} ms, p99 {ticks['p99']:.1f} ms, max "
            f"{ticks['max']:.0f} ms (node ticks p50 {ticks['node_p50']:.1f}, p99 "
            f"{ticks['node_p99']:.1f} ms); without the models p50 {ticks['map_p50']:.1f}, p99 "
            f"{ticks['map_p99']:.1f}, max {ticks['map_max']:.0f} ms; peak memory "
            f"{self.peak_rss_mb:.0f} MiB"
        )


def make_report(
    result: RunResult,
    coverage: Coverage,
    frontiers: FrontierConfig,
    selection: str,
    interventions: dict[str, int],
    turned_rad: float | None = None,
    distance_m: float | None = None,
    models: dict[str, str] | None = None,
) -> RunReport:
    """The report of ``result``; ``turned_rad``/``distance_m`` override the estimates.

    ``models`` names what scored edges and drove (``{"trav": ..., "bc": ...}``; ``"oracle"``
    for a ground-truth stand-in).
    """
    return RunReport(
        map=result.map_name,
        selection=selection,
        end=result.end.value,
        coverage=coverage.coverage,
        reachable_cells=coverage.reachable_cells,
        visited_cells=coverage.visited_cells,
        centre_coverage=coverage.centre_coverage,
        centre_reachable_cells=coverage.centre_reachable_cells,
        area_m2=(frontiers.zone_cells * frontiers.cell_size_m) ** 2,
        cell_area_m2=frontiers.cell_size_m**2,
        distance_m=result.distance_m if distance_m is None else distance_m,
        duration_s=result.duration_s,
        turned_rad=result.turned_rad if turned_rad is None else turned_rad,
        nodes=result.nodes,
        replans=result.replans,
        goal_timeouts=len(result.timeouts),
        safety_stops=len(result.stops),
        interventions=interventions,
        intervention_log=tuple(
            (round(r.stamp_ns * 1e-9, 1), r.cause, r.edge) for r in result.interventions
        ),
        frontier_retries=result.frontier_retries,
        self_stops=len(result.self_stops),
        models=tuple((models or {}).items()),
        tick_ms=_tick_summary(result),
        peak_rss_mb=result.peak_rss_mb,
    )


def _tick_summary(result: RunResult) -> tuple[tuple[str, float], ...]:
    """The tick-time quantiles of ``result`` (empty for a run without ticks)."""
    if not len(result.tick_s):
        return ()
    has_nodes = bool(result.node_ticks.any())
    return (
        ("p50", result.tick_ms(0.5)),
        ("p99", result.tick_ms(0.99)),
        ("max", result.tick_ms(1.0)),
        ("node_p50", result.tick_ms(0.5, nodes_only=True) if has_nodes else 0.0),
        ("node_p99", result.tick_ms(0.99, nodes_only=True) if has_nodes else 0.0),
        ("map_p50", result.tick_ms(0.5, without_models=True)),
        ("map_p99", result.tick_ms(0.99, without_models=True)),
        ("map_max", result.tick_ms(1.0, without_models=True)),
    )


def _rounded(value: float | None) -> float | None:
    return None if value is None else round(value, 2)


def save_report_json(report: RunReport, path: Path) -> None:
    """Write the report as one JSON object."""
    path.write_text(json.dumps(report.to_dict(), indent=2) + "\n")


def _legend_handles() -> list[object]:
    """Matplotlib legend handles of :data:`topomap.palette.MAP_LEGEND`, drawn as the map is."""
    from matplotlib.lines import Line2D

    handles: list[object] = []
    for entry in palette.MAP_LEGEND:
        colour = hex_colour(entry.rgb)
        if entry.shape == "edge":
            handles.append(Line2D([], [], color=colour, lw=1.6, label=entry.label))
        else:
            handles.append(
                Line2D([], [], ls="", marker="D", markerfacecolor="none",
                       markeredgecolor=colour, label=entry.label)
            )  # fmt: skip
    return handles


def save_map_picture(
    topo: TopoMap,
    path: Path,
    trajectory_xy: FloatArray | None = None,
    frontiers: FrontierConfig | None = None,
    title: str = "",
) -> None:
    """PNG of the map in :mod:`topomap.palette`'s colours, with its legend.

    Nodes are coloured by height, edges by state, driven edges blue, frontier nodes magenta, as
    in the labeling app and the live view. With ``frontiers`` only the active frontier nodes
    (:func:`~topomap.frontiers.active_frontier_nodes`) are drawn: the retired ones, whose cells
    were visited since, would cover an explored hectare in diamonds.

    Args:
        topo: the map (with resolved edge states).
        path: the PNG to write.
        trajectory_xy: (K, 2) the robot's path, map frame, drawn thin.
        frontiers: when given, the zone's outline is drawn.
        title: the picture's title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Rectangle

    p = topo.positions
    span = _picture_span_m(topo, frontiers)
    # Drawn at the paper's 20 m scale up to 30 m; larger maps get a larger figure and thinner
    # strokes and dots in proportion, so that 1 ha shows nodes and frontiers, not a blot.
    inches = 7.0 if span <= 30.0 else 11.0
    shrink = min(1.0, (20.0 / span) * (inches / 7.0))
    fig, ax = plt.subplots(figsize=(inches, inches), dpi=120 if inches == 7.0 else 150)
    try:
        if topo.num_edges:
            segments = p[topo.edges][:, :, :2]
            colours = palette.edge_rgb(topo.edge_kinds, topo.edge_states) / 255.0
            driven = topo.edge_kinds == EdgeKind.DRIVEN.code
            widths = np.where(driven, max(0.5, 1.6 * shrink), max(0.12, 0.6 * shrink))
            if span > 30.0:  # the dense r-edges of a large map fade, so its nodes show through
                colours = np.column_stack([colours, np.where(driven, 1.0, 0.45)])
            ax.add_collection(LineCollection(list(segments), colors=colours, linewidths=widths))
        if trajectory_xy is not None and len(trajectory_xy):
            ax.plot(
                trajectory_xy[:, 0], trajectory_xy[:, 1], color=hex_colour(palette.TRACK_RGB),
                lw=0.4, alpha=0.5,
            )  # fmt: skip
        visited = topo.visited_mask
        if visited.any():
            dots = ax.scatter(
                p[visited, 0],
                p[visited, 1],
                c=p[visited, 2],
                cmap=palette.HEIGHT_COLOURMAP,
                s=max(3.0, 14 * shrink**2),
                linewidths=0,
                zorder=3,
            )
            fig.colorbar(dots, ax=ax, shrink=0.7, label="height (m)")
        frontier = topo.frontier_mask
        if frontiers is not None:
            frontier = np.zeros(topo.num_nodes, dtype=bool)
            frontier[active_frontier_nodes(topo, frontiers, GridExtent.ZONE)] = True
        ax.scatter(
            p[frontier, 0], p[frontier, 1], marker="D", facecolors="none",
            edgecolors=hex_colour(palette.FRONTIER_RGB), s=max(6.0, 16 * shrink**2),
            linewidths=max(0.6, shrink), zorder=4,
        )  # fmt: skip
        if frontiers is not None and visited.any():
            first = p[np.flatnonzero(visited)[0], :2]
            half = frontiers.zone_size_m / 2.0
            ax.add_patch(
                Rectangle(
                    (first[0] - half, first[1] - half),
                    2 * half,
                    2 * half,
                    fill=False,
                    ls="--",
                    color=hex_colour(palette.ZONE_RGB),
                )
            )
        ax.set_aspect("equal")
        ax.autoscale_view()
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.legend(
            handles=_legend_handles(), loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3,
            fontsize="small", title=palette.HEIGHT_NOTE, title_fontsize="small",
        )  # fmt: skip
        ax.set_title(title or "explored map")
        fig.savefig(path, bbox_inches="tight")
    finally:
        plt.close(fig)
    logger.info("wrote map picture %s", path)


def _picture_span_m(topo: TopoMap, frontiers: FrontierConfig | None) -> float:
    """The larger side (m) of what the map picture shows: the zone, or the nodes' extent."""
    if frontiers is not None:
        return float(frontiers.zone_size_m)
    if topo.num_nodes == 0:
        return 1.0
    return max(1.0, float(np.ptp(topo.positions[:, :2], axis=0).max()))


def site_positions(topo: TopoMap, result: RunResult, site: Site) -> FloatArray:
    """(N, 3) node positions of the run's map in the site frame."""
    return map_to_site(topo.positions, result.origin, site)
