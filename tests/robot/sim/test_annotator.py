"""``topomap sim label --queue``: the simulated annotator labels the queue's first N edges."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import get_args

import cv2
import numpy as np
import pytest

from labeltool.cli import QueueName as AppQueueName
from labeltool.session import ClientSession, Labeler, LeaseBook, MapContext
from robot.cli import QueueName, sim_label
from robot.sim.annotator import SIM_ANNOTATOR, judge_edges
from robot.sim.site import SiteConfig, generate_site
from topomap.config import FrontierConfig, MapConfig
from topomap.errors import ConfigError
from topomap.geometry.frames import quaternion_from_yaw
from topomap.graph import build_map
from topomap.model import Traversability
from topomap.queue import QueueKind, labelable_mask, probability_array, rank_edges
from topomap.robot_config import RobotConfig
from topomap.store import ORACLE_ANNOTATOR, ImageRecord, RecordingWrite, Store

MAP = "drive"
MODEL = "trav-test"


def _jpeg(node: int, camera: int) -> bytes:
    rng = np.random.default_rng(1000 * node + camera)
    ok, data = cv2.imencode(".jpg", rng.integers(0, 255, (224, 224, 3), dtype=np.uint8))
    assert ok
    return bytes(data)


def write_sim_store(db: Path, robot: RobotConfig) -> int:
    """A drive in procedural site 2 (three rows 2 m apart around its centre; a third of the
    labelable edges are untraversable) with frontiers, stored under the site's name, and random
    edge predictions of model MODEL."""
    site = generate_site(2, SiteConfig(size_x_m=20.0, size_y_m=20.0))
    xs, ys, yaws = [], [], []
    for row in range(3):
        forward = row % 2 == 0
        for i in range(9):
            xs.append(6.0 + (i if forward else 8 - i))
            ys.append(8.0 + 2.0 * row)
            yaws.append(0.0 if forward else np.pi)
    xy = np.stack([xs, ys], axis=1)
    positions = np.column_stack([xy, site.height_at(xy)])
    cameras = [c.model() for c in robot.cameras]
    n = len(xs)
    built = build_map(
        positions, quaternion_from_yaw(np.array(yaws)), np.arange(n, dtype=np.int64) * 10**9,
        MapConfig(), cameras, frontiers=FrontierConfig(),
    )  # fmt: skip
    topo = built.topo
    images = [
        ImageRecord(node, cam.name, int(topo.stamps_ns[node]), _jpeg(node, c), "jpeg", 224, 224)
        for node in np.flatnonzero(topo.visited_mask).tolist()
        for c, cam in enumerate(cameras)
    ]
    write = RecordingWrite(
        sha256=hashlib.sha256(b"sim-store").hexdigest(), path="/recordings/drive.mcap",
        format="ros2-mcap", summary={"nodes": n}, built=built, first_new_node=0,
        images=images, samples=[], cameras=cameras,
    )  # fmt: skip
    rng = np.random.default_rng(0)
    with Store.open(db) as store:
        info = store.get_or_create_map(site.name, MAP, site.origin, robot)
        store.add_recording(info.id, write)
        store.register_model(MODEL, "trav", "runs/trav-test", {})
        store.add_predictions(
            info.id, MODEL, {e: float(rng.uniform()) for e in range(topo.num_edges)}
        )
        return info.id


@pytest.fixture
def db(tmp_path: Path, sim_robot: RobotConfig) -> Path:
    path = tmp_path / "sim.sqlite"
    write_sim_store(path, sim_robot)
    return path


def app_queue(db: Path, queue: QueueKind, model: str | None = MODEL) -> list[int]:
    """The edges the labeling app would offer a person, best first."""
    with Store.open(db, create=False) as store:
        info = store.get_map(MAP)
        built = store.load_built(info.id)
        assert built is not None
        session = ClientSession(0, "alice", MapContext(info, built.topo), queue, model)
        return [int(e) for e in Labeler(store, LeaseBook()).candidates(session)]


def run_sim_label(
    capsys: pytest.CaptureFixture[str], db: Path, **options: object
) -> dict[str, object]:
    sim_label(db=str(db), map=MAP, occlusion=False, json_output=True, **options)  # type: ignore[arg-type]
    result: dict[str, object] = json.loads(capsys.readouterr().out)
    return result


@pytest.mark.parametrize("queue", ["uncertain", "frontier-paths", "frontier", "all"])
def test_labels_exactly_the_first_n_edges_of_the_queue(
    db: Path, capsys: pytest.CaptureFixture[str], queue: str
) -> None:
    kind = QueueKind.parse(queue)
    offered = app_queue(db, kind)
    assert len(offered) > 12, "the drive has enough labelable edges"
    first = run_sim_label(capsys, db, queue=queue, model=MODEL, limit=5)
    assert first["edges"] == offered[:5]
    assert first["queue_length"] == len(offered)
    assert first["annotator"] == SIM_ANNOTATOR and first["model"] == MODEL
    # Its labels count as a person's: those edges leave the queue, the next run takes the next.
    after = app_queue(db, kind)
    assert not set(after) & set(offered[:5])
    if kind is not QueueKind.FRONTIER_PATHS:  # there, labels reroute the paths and re-rank
        assert after == [e for e in offered if e not in offered[:5]]
    second = run_sim_label(capsys, db, queue=queue, model=MODEL, limit=4)
    assert second["edges"] == after[:4]
    with Store.open(db, create=False) as store:
        info = store.get_map(MAP)
        labels = store.labels(info.id)
        assert store.image_labels(info.id) == []  # a person labels edges, not images
        truth = {
            lab.edge_index: lab.state
            for lab in judge_edges(store, info, has_occlusion=False).labels
        }
    assert [lab.edge_index for lab in labels] == [*offered[:5], *second["edges"]]  # type: ignore[misc]
    assert {lab.annotator for lab in labels} == {SIM_ANNOTATOR}
    assert set(truth.values()) == {Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE}
    # Each label is the ground truth (or "can't tell" where no image sees the other end).
    for lab in labels:
        assert lab.state is truth.get(lab.edge_index, Traversability.UNKNOWN)


def test_shuffle_seed_draws_a_reproducible_random_subset_of_the_queue(
    db: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    offered = app_queue(db, QueueKind.ALL)
    drawn = run_sim_label(capsys, db, queue="all", limit=6, shuffle_seed=3)
    edges = drawn["edges"]
    assert isinstance(edges, list) and len(edges) == 6 and len(set(edges)) == 6
    assert set(edges) <= set(offered)
    assert edges != offered[:6], "a random draw, not the queue's head"
    assert drawn["shuffle_seed"] == 3
    # The draw is the queue permuted with the seed: reproducible, and uniform over the queue.
    rng_order = np.random.default_rng(3).permutation(len(offered))
    assert edges == [offered[i] for i in rng_order[:6]]
    with pytest.raises(ConfigError, match="shuffle-seed"):
        sim_label(db=str(db), map=MAP, shuffle_seed=1)


def test_the_uncertain_queue_is_rank_edges_on_the_store(
    db: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with Store.open(db, create=False) as store:
        info = store.get_map(MAP)
        built = store.load_built(info.id)
        assert built is not None
        topo = built.topo
        p = probability_array(store.edge_predictions(info.id, MODEL), topo.num_edges)
    expected = rank_edges(
        topo, QueueKind.UNCERTAIN, labelled=np.zeros(topo.num_edges, bool), probabilities=p
    )
    result = run_sim_label(capsys, db, queue="uncertain", model=MODEL, limit=7)
    assert result["edges"] == expected[:7].tolist()
    # The nearest-0.5 edges of all labelable edges.
    margins = np.abs(p - 0.5)
    chosen = np.array(result["edges"])
    rest = np.setdiff1d(np.flatnonzero(labelable_mask(topo)), chosen)
    assert margins[chosen].max() <= margins[rest].min()


def test_oracle_labels_leave_the_queue_as_it_was(
    db: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    offered = app_queue(db, QueueKind.UNCERTAIN)
    sim_label(db=str(db), map=MAP, occlusion=False)  # the oracle labels every edge
    capsys.readouterr()
    result = run_sim_label(capsys, db, queue="uncertain", model=MODEL, limit=3)
    assert result["queue_length"] == len(offered)
    assert result["edges"] == offered[:3]
    with Store.open(db, create=False) as store:
        labels = store.labels(store.get_map(MAP).id)
    assert {lab.annotator for lab in labels} == {ORACLE_ANNOTATOR, SIM_ANNOTATOR}


def test_other_annotator_name_and_no_limit_labels_the_whole_queue(
    db: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    offered = app_queue(db, QueueKind.FRONTIER, model=None)
    result = run_sim_label(capsys, db, queue="frontier", annotator="sim-bob")
    assert result["edges"] == offered and result["model"] is None
    assert app_queue(db, QueueKind.FRONTIER, model=None) == []
    assert run_sim_label(capsys, db, queue="frontier", limit=3)["edges"] == []


def test_a_checkpoint_folder_already_scored_names_its_predictions(
    db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "runs" / MODEL  # predict trav stores a folder's predictions by its name
    folder.mkdir(parents=True)
    offered = app_queue(db, QueueKind.UNCERTAIN)
    result = run_sim_label(capsys, db, queue="uncertain", model=str(folder), limit=2)
    assert result["model"] == MODEL
    assert result["edges"] == offered[:2]


def test_bad_options_say_what_to_do(db: Path) -> None:
    with pytest.raises(ConfigError, match="--limit goes with --queue"):
        sim_label(db=str(db), map=MAP, limit=3)
    with pytest.raises(ConfigError, match="--queue uncertain ranks by a model's predictions"):
        sim_label(db=str(db), map=MAP, queue="uncertain")
    with pytest.raises(ConfigError, match="needs a name other than 'oracle'"):
        sim_label(db=str(db), map=MAP, queue="all", annotator=ORACLE_ANNOTATOR)
    with pytest.raises(ConfigError, match="--limit -1 must be >= 0"):
        sim_label(db=str(db), map=MAP, queue="all", limit=-1)
    with pytest.raises(
        ConfigError, match=r"--model nosuch: no model 'nosuch' in the store.*trav-sim.*predict trav"
    ):
        sim_label(db=str(db), map=MAP, queue="uncertain", model="nosuch")


def test_every_queue_kind_is_a_command_line_choice() -> None:
    kinds = {kind.value for kind in QueueKind}
    assert set(get_args(QueueName)) == kinds
    assert set(get_args(AppQueueName)) == kinds


@pytest.mark.slow
def test_a_folder_not_yet_scored_is_scored_first(
    tmp_path: Path, sim_robot: RobotConfig, capsys: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "sim.sqlite"
    write_sim_store(db, sim_robot)
    result = run_sim_label(capsys, db, queue="uncertain", model="trav-sim", limit=4)
    assert result["model"] == "trav-sim"
    with Store.open(db, create=False) as store:
        info = store.get_map(MAP)
        built = store.load_built(info.id)
        assert built is not None
        p = probability_array(store.edge_predictions(info.id, "trav-sim"), built.topo.num_edges)
    chosen = np.array(result["edges"])
    assert len(chosen) == 4
    open_predicted = np.flatnonzero(labelable_mask(built.topo) & ~np.isnan(p))
    rest = np.setdiff1d(open_predicted, chosen)
    assert np.abs(p[chosen] - 0.5).max() <= np.abs(p[rest] - 0.5).min()


def test_with_occlusion_the_labels_are_the_rendered_oracle(
    db: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    offered = app_queue(db, QueueKind.UNCERTAIN)
    sim_label(db=str(db), map=MAP, queue="uncertain", model=MODEL, limit=3, json_output=True)
    assert json.loads(capsys.readouterr().out)["edges"] == offered[:3]
    with Store.open(db, create=False) as store:
        info = store.get_map(MAP)
        labels = store.labels(info.id)
        truth = {
            lab.edge_index: lab.state for lab in judge_edges(store, info, edges=offered[:3]).labels
        }
    assert [(lab.edge_index, lab.state) for lab in labels] == [(e, truth[e]) for e in offered[:3]]


def test_a_second_annotator_reviews_the_disagreement_queue(
    db: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run_sim_label(capsys, db, queue="all", limit=40)
    offered = app_queue(db, QueueKind.DISAGREEMENT)
    assert len(offered) > 2, "the random model disagrees with some ground truth"
    result = run_sim_label(capsys, db, queue="disagreement", model=MODEL, limit=2, annotator="b")
    assert result["edges"] == offered[:2]
