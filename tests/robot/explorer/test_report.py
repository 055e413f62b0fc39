from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from robot.explorer import EndReason, InterventionRecord, RunResult
from robot.report import Coverage, RunReport, classify_interventions, make_report, truth_coverage
from robot.sim.site import Rock, Site
from robot.sim.truth import compute_truth
from topomap.config import FrontierConfig
from topomap.geometry.geodesy import GeoOrigin
from topomap.model import TopoMap


def _visited(xy: list[tuple[float, float]]) -> TopoMap:
    n = len(xy)
    return TopoMap(
        positions=np.array([(x, y, 0.0) for x, y in xy]),
        orientations=np.tile([0.0, 0, 0, 1], (n, 1)),
        node_kinds=np.zeros(n, np.int8),
        stamps_ns=np.arange(n, dtype=np.int64),
        edges=np.zeros((0, 2), np.int64),
        edge_kinds=np.zeros(0, np.int8),
        edge_states=np.zeros(0, np.int8),
        edge_visibility=np.zeros(0, np.int8),
    )


def test_coverage_counts_reachable_and_visited_cells() -> None:
    # A 4 x 4 zone of 2 m cells centred on (4, 4) on an empty 8 m site: 16 reachable cells.
    site = Site.flat(8.0, 8.0)
    truth = compute_truth(site)
    frontiers = FrontierConfig(cell_size_m=2.0, zone_cells=4)
    topo = _visited([(4.0, 4.0), (5.0, 4.0), (6.5, 4.5), (1.0, 1.0)])
    coverage = truth_coverage(topo, frontiers, site, truth, topo.positions)
    assert coverage.reachable_cells == 16
    # (4, 4) and (5, 4) share cell (2, 2); (6.5, 4.5) is (3, 2); (1, 1) is (0, 0).
    assert coverage.visited_cells == 3
    assert coverage.coverage == 3 / 16
    assert coverage.centre_reachable_cells == 16


def test_a_rock_on_a_cell_centre_leaves_the_cell_reachable_but_not_its_centre() -> None:
    site = dataclasses.replace(Site.flat(8.0, 8.0), rocks=(Rock(1.0, 7.0, 0.5),))
    truth = compute_truth(site)
    frontiers = FrontierConfig(cell_size_m=2.0, zone_cells=4)
    topo = _visited([(4.0, 4.0)])
    coverage = truth_coverage(topo, frontiers, site, truth, topo.positions)
    assert coverage.reachable_cells == 16
    assert coverage.centre_reachable_cells == 15


def test_interventions_are_classified_by_the_truth_or_by_the_edge_kind() -> None:
    records = (
        InterventionRecord(1, "collision with log0", 7, is_driven_edge=False),
        InterventionRecord(2, "unsafe ground (water)", 9, is_driven_edge=True),
        InterventionRecord(3, "collision with tree1", None, is_driven_edge=False),
    )
    result = RunResult(
        map_id=1, map_name="m", end=EndReason.EXPLORED, duration_s=1.0, nodes=1, replans=1,
        interventions=records, timeouts=(), stops=(), trajectory=np.zeros((0, 4)),
        origin=GeoOrigin(45.0, -73.0, 0.0),
    )  # fmt: skip
    assert classify_interventions(result) == {"traversability": 1, "bc": 1, "other": 1}
    truly = {7: True, 9: False}
    assert classify_interventions(result, truly.__getitem__) == {
        "traversability": 1,
        "bc": 1,
        "other": 1,
    }
    assert classify_interventions(result, lambda _: False) == {
        "traversability": 2,
        "bc": 0,
        "other": 1,
    }


def _report(interventions: dict[str, int], distance_m: float, models: dict[str, str]) -> RunReport:
    result = RunResult(
        map_id=1, map_name="m", end=EndReason.EXPLORED, duration_s=60.0, nodes=3, replans=2,
        interventions=(), timeouts=(), stops=(), trajectory=np.zeros((0, 4)),
        origin=GeoOrigin(45.0, -73.0, 0.0),
    )  # fmt: skip
    coverage = Coverage(10, 9, np.zeros((0, 2), np.int64), 10, 9)
    frontiers = FrontierConfig(cell_size_m=2.0, zone_cells=4)
    return make_report(
        result, coverage, frontiers, "kinematic", interventions, distance_m=distance_m,
        models=models,
    )  # fmt: skip


def test_interventions_per_100m_and_the_distance_between_them() -> None:
    report = _report(
        {"traversability": 3, "bc": 1, "other": 0}, 250.0, {"trav": "data/models/trav-sim"}
    )
    assert report.interventions_per_100m == pytest.approx(
        {"traversability": 1.2, "bc": 0.4, "other": 0.0, "total": 1.6}
    )
    assert report.mean_distance_between_interventions_m == 62.5
    data = json.loads(json.dumps(report.to_dict()))
    assert data["interventions_per_100m"]["total"] == 1.6
    assert data["mean_distance_between_interventions_m"] == 62.5
    assert data["is_upper_bound"] is False
    assert "interventions per 100 m 1.6 (traversability 1.2, bc 0.4, other 0.0)" in (
        report.to_text()
    )
    assert "one every 62.5 m driven" in report.to_text()


def test_a_run_without_interventions_or_distance_and_the_oracle_bound() -> None:
    quiet = _report({"traversability": 0, "bc": 0, "other": 0}, 0.0, {"trav": "oracle"})
    assert quiet.interventions_per_100m["total"] == 0.0
    assert quiet.mean_distance_between_interventions_m is None
    assert quiet.to_dict()["mean_distance_between_interventions_m"] is None
    assert quiet.is_upper_bound and "an upper bound" in quiet.to_text()
    assert "none over the run" in quiet.to_text()
