from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest
from explore_factories import SmallRun, explore_small, small_site

from robot.backends.sim import SimFaults
from robot.explorer import EndReason
from robot.report import (
    Coverage,
    classify_interventions,
    make_report,
    save_map_picture,
    save_report_json,
    site_positions,
    truth_coverage,
)
from topomap.model import EdgeKind, NodeKind, Traversability
from topomap.planning.explore import ExploreConfig
from topomap.robot_config import RobotConfig
from topomap.store import Store


def test_run_explores_the_zone_until_no_frontier_is_reachable(small_run: SmallRun) -> None:
    result = small_run.result
    assert result.end is EndReason.EXPLORED
    assert result.nodes > 20
    site = small_site()
    with Store.open(small_run.db) as store:
        topo = store.load_map(result.map_id, model="oracle-trav")
    positions = site_positions(topo, result, site)
    coverage = truth_coverage(
        topo, small_run.robot.frontiers, site, small_run.backend.truth, positions
    )
    assert coverage.reachable_cells > 20
    assert coverage.coverage >= 0.9


def test_every_node_image_edge_and_prediction_is_in_the_store(small_run: SmallRun) -> None:
    result = small_run.result
    with Store.open(small_run.db) as store:
        built = store.load_built(result.map_id)
        assert built is not None
        topo = built.topo
        visited = np.flatnonzero(topo.node_kinds == NodeKind.VISITED.code)
        assert len(visited) == result.nodes
        for node in visited[:: max(1, len(visited) // 5)]:
            images = store.node_images(result.map_id, int(node))
            assert [i.camera for i in images] == list(small_run.robot.camera_names)
            assert all(i.encoding == "jpeg" and i.data[:2] == b"\xff\xd8" for i in images)
        predictions = store.edge_predictions(result.map_id, "oracle-trav")
        # Every edge whose ends see each other in some image has a prediction.
        seen = {
            tuple(sorted(pair))
            for pair in zip(
                built.visibility.viewer.tolist(), built.visibility.target.tolist(), strict=True
            )
        }
        index = {(int(a), int(b)): k for k, (a, b) in enumerate(topo.edges)}
        assert {index[pair] for pair in seen} <= set(predictions)
        assert set(predictions.values()) <= {0.0, 1.0}


def test_planning_never_walked_an_unknown_or_predicted_untraversable_edge(
    small_run: SmallRun,
) -> None:
    # Runtime marks come only from timeouts and interventions of edges the planner chose.
    result = small_run.result
    with Store.open(small_run.db) as store:
        predictions = store.edge_predictions(result.map_id, "oracle-trav")
        topo = store.load_map(result.map_id, model="oracle-trav")
    blamed = [r.edge for r in result.interventions if r.edge is not None] + list(result.timeouts)
    for edge in blamed:
        assert predictions.get(edge, 1.0 if topo.edge_kinds[edge] == 0 else -1.0) >= 0.5
        assert topo.edge_states[edge] == Traversability.UNTRAVERSABLE.code


def test_report_json_and_picture(small_run: SmallRun, tmp_path) -> None:
    result = small_run.result
    site = small_site()
    with Store.open(small_run.db) as store:
        topo = store.load_map(result.map_id, model="oracle-trav")
    coverage = truth_coverage(
        topo,
        small_run.robot.frontiers,
        site,
        small_run.backend.truth,
        site_positions(topo, result, site),
    )
    report = make_report(
        result, coverage, small_run.robot.frontiers, "kinematic", classify_interventions(result)
    )
    save_report_json(report, tmp_path / "report.json")
    data = json.loads((tmp_path / "report.json").read_text())
    for key in ("coverage", "reachable_cells", "visited_cells", "distance_m", "duration_s"):
        assert key in data
    assert set(data["interventions"]) == {"traversability", "bc", "other"}
    assert sum(data["interventions"].values()) == len(result.interventions)
    assert data["distance_m"] == pytest.approx(result.distance_m, abs=0.01)
    save_map_picture(
        topo, tmp_path / "map.png", result.trajectory[:, :2], small_run.robot.frontiers
    )
    assert (tmp_path / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_goal_timeouts_mark_edges_untraversable_and_trigger_replans(
    sim_robot: RobotConfig, tmp_path
) -> None:
    # With a timeout shorter than any drive, every waypoint times out: each timeout marks the
    # edge toward it (a runtime mark in the store; a DRIVEN edge at its third), the next plan
    # avoids it, and the run ends when no frontier is reachable any more (without second tries,
    # which would reopen marks: planning/test_explore.py tests those).
    result, _ = explore_small(
        sim_robot, tmp_path / "t.sqlite", goal_timeout_s=0.5, has_second_tries=False
    )
    assert result.end is EndReason.EXPLORED
    assert len(result.timeouts) >= 3
    assert result.replans >= len(result.timeouts)
    with Store.open(tmp_path / "t.sqlite") as store:
        topo = store.load_map(result.map_id, model="oracle-trav")
    strikes = ExploreConfig().driven_edge_strikes
    for edge, failures in Counter(result.timeouts).items():
        is_driven = topo.edge_kinds[edge] == EdgeKind.DRIVEN.code
        due = strikes if is_driven else 1
        assert failures <= due, f"edge {edge} failed {failures} times, marked at {due}"
        if failures == due:
            assert topo.edge_states[edge] == Traversability.UNTRAVERSABLE.code


@pytest.mark.slow
def test_stale_gps_stops_the_robot_and_ends_the_run(sim_robot: RobotConfig, tmp_path) -> None:
    result, backend = explore_small(
        sim_robot, tmp_path / "s.sqlite", faults=SimFaults(gps_dropout_after_s=6.0)
    )
    assert result.end is EndReason.SENSORS
    assert any("GPS fix" in stop.reason for stop in result.stops)
    first_stop_s = result.stops[0].stamp_ns * 1e-9
    assert 6.0 < first_stop_s <= 7.2  # within a tick of the fix turning 1 s old
    assert result.stops[-1].reason.endswith("giving up")
    # From the first stop on the robot only braked (1.5 m/s² from at most 1 m/s: under a
    # second), then stood still for the remaining 10 s.
    track = np.array(backend.track)
    braked = track[track[:, 0] * 1e-9 >= first_stop_s + 1.0]
    assert len(braked) >= 40
    assert np.ptp(braked[:, 1]) < 1e-6 and np.ptp(braked[:, 2]) < 1e-6


def test_every_tick_is_timed_and_the_report_gives_the_quantiles(small_run: SmallRun) -> None:
    result = small_run.result
    assert len(result.tick_s) == len(result.model_tick_s) == len(result.node_ticks)
    assert len(result.tick_s) >= len(result.trajectory)  # stale-sensor ticks have no pose
    assert np.all(result.tick_s > 0)
    assert np.all((result.model_tick_s >= 0) & (result.model_tick_s <= result.tick_s + 1e-9))
    # A node is added at most once per tick, and every visited node but the first of a
    # put-back came with one (the explorer adds the first node of the run at its first tick).
    assert 0 < int(result.node_ticks.sum()) <= result.nodes
    assert result.peak_rss_mb > 50
    report = make_report(result, _coverage(small_run), small_run.robot.frontiers, "kinematic", {})
    ticks = dict(report.tick_ms)
    assert ticks["p50"] <= ticks["p99"] <= ticks["max"]
    assert ticks["map_p99"] <= ticks["p99"] + 1e-6
    assert ticks["node_p50"] >= ticks["p50"]  # node ticks carry the store writes and scoring
    data = report.to_dict()
    assert data["tick_ms"]["p99"] == pytest.approx(ticks["p99"], abs=0.01)
    assert data["peak_rss_mb"] == pytest.approx(result.peak_rss_mb, abs=0.1)
    assert "tick p50" in report.to_text() and "peak memory" in report.to_text()


def _coverage(run: SmallRun) -> Coverage:
    site = small_site()
    with Store.open(run.db) as store:
        topo = store.load_map(run.result.map_id, model="oracle-trav")
    positions = site_positions(topo, run.result, site)
    return truth_coverage(topo, run.robot.frontiers, site, run.backend.truth, positions)
