"""The hindsight dataset: transforms by hand, export round trip, window boundaries, errors."""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from bc_factories import Drive, image_for, sim_robot, tiny_config

from models.datasets.bc import (
    BCDatasetError,
    BCWindows,
    EpisodeMark,
    ExportSummary,
    delta_pose_from_velocity,
    export_bc_dataset,
    hindsight_goal,
    load_bc_dataset,
    split_episodes,
)
from topomap.geometry.frames import quaternion_from_yaw
from topomap.store import Store

Exported = tuple[Path, ExportSummary, list[Path]]


def test_hindsight_goal_matches_hand_computed_case() -> None:
    # Robot at (2, 1) facing north (yaw 90 deg); a point 3 m north and 1 m east of it is
    # 3 m ahead and 1 m to the right (y = -1) in base_link.
    goal = hindsight_goal(np.array([2.0, 1.0, 0.5]), quaternion_from_yaw(math.pi / 2),
                          np.array([3.0, 4.0, 0.7]))  # fmt: skip
    np.testing.assert_allclose(goal, [3.0, -1.0, 0.2], atol=1e-12)


def test_delta_pose_of_a_quarter_turn_is_the_arc_chord() -> None:
    # v = pi/2 m/s, omega = pi/2 rad/s for 1 s: a quarter circle of radius 1 m to the left.
    delta = delta_pose_from_velocity(
        np.array([math.pi / 2, 1.0]), np.array([math.pi / 2, 0.0]), 1.0
    )
    np.testing.assert_allclose(delta[0, :2, 3], [1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(delta[0, :2, :2], [[0.0, -1.0], [1.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(
        delta[1], np.array([[1, 0, 0, 1.0], [0, 1, 0, 0], [0, 0, 1, 0]]), atol=1e-12
    )


def test_split_episodes_at_gaps() -> None:
    stamps = np.array([0, 200, 400, 1000, 1200, 1400, 2000]) * 1_000_000
    assert split_episodes(stamps, 200_000_000).tolist() == [0, 0, 0, 1, 1, 1, 2]


def test_export_round_trip_keeps_poses_actions_and_images(exported: Exported) -> None:
    root, summary, _ = exported
    files = load_bc_dataset(root)
    info = json.loads((root / "info.json").read_text())
    assert info["fps"] == 5.0 and info["cameras"] == ["left", "front", "right"]
    assert summary.frames == 80 and summary.skipped_ticks == 10
    # First recording, tick 12: moving at the commanded 0.8 m/s, turning 0.0 (phase 1).
    assert files.frames.actions[12].tolist() == pytest.approx([0.8, 0.0])
    for camera in ("left", "front", "right"):
        jpeg = cv2.imencode(".jpg", cv2.cvtColor(image_for(camera, 7, 56), cv2.COLOR_RGB2BGR))[1]
        decoded = cv2.imdecode(jpeg, cv2.IMREAD_COLOR)
        assert decoded is not None
        want = cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB)
        np.testing.assert_array_equal(files.images[camera][7], want)


def test_episodes_split_at_recordings_and_camera_gaps(exported: Exported) -> None:
    files = load_bc_dataset(exported[0])
    # 40 ticks; then 50 ticks with ticks 16..25 missing camera frames -> 16 + 24.
    assert files.frames.spans.tolist() == [[0, 40], [40, 56], [56, 80]]


def test_windows_never_cross_episode_boundaries(exported: Exported) -> None:
    files = load_bc_dataset(exported[0])
    cfg = tiny_config()
    windows = BCWindows(files, cfg)
    spans = files.frames.spans
    assert len(windows) == sum(int(b - a - 1) for a, b in spans)
    for index in range(len(windows)):
        t = int(windows._times[index])
        episode = int(files.frames.episode_of[t])
        start, stop = spans[episode]
        item = windows.window(index, cfg.goal_horizon_steps)
        n_hist_pad = max(0, cfg.history_len - 1 - (t - start))
        assert item["obs_is_pad"].tolist() == [i < n_hist_pad for i in range(cfg.history_len)]
        n_act_pad = max(0, t + cfg.action_horizon - stop)
        assert int(item["action_is_pad"].sum()) == n_act_pad
        assert int(item["goal_k"]) == min(cfg.goal_horizon_steps, stop - 1 - t) >= 1
        # Padded entries carry no data from outside the episode.
        assert float(item["delta_poses"][item["obs_is_pad"]].abs().sum()) == 0.0
        assert float(item["past_actions"][item["past_action_is_pad"]].abs().sum()) == 0.0


def test_window_goal_is_future_pose_in_robot_frame(exported: Exported) -> None:
    files = load_bc_dataset(exported[0])
    windows = BCWindows(files, tiny_config())
    f = files.frames
    item = windows.window(20, 3)
    t = int(windows._times[20])
    want = hindsight_goal(f.positions[t], f.orientations[t], f.positions[t + 3])
    np.testing.assert_allclose(item["goal_robot"].numpy(), want, atol=1e-5)
    np.testing.assert_allclose(item["actions"].numpy(), f.actions[t : t + 5], atol=1e-6)
    np.testing.assert_allclose(item["past_actions"].numpy(), f.actions[t - 4 : t], atol=1e-6)


def test_goal_offsets_cover_one_to_l_and_change_with_epoch(exported: Exported) -> None:
    files = load_bc_dataset(exported[0])
    cfg = tiny_config()
    windows = BCWindows(files, cfg)
    ks = [int(windows[i]["goal_k"]) for i in range(30)]
    assert min(ks) >= 1 and max(ks) <= cfg.goal_horizon_steps and len(set(ks)) > 3
    assert ks == [int(windows[i]["goal_k"]) for i in range(30)]
    windows.set_epoch(1)
    assert ks != [int(windows[i]["goal_k"]) for i in range(30)]


def test_flagged_episodes_are_excluded_unless_asked(tmp_path: Path, exported: Exported) -> None:
    _, _, paths = exported
    store_path = paths[0].parent / "store.sqlite"
    with Store.open(store_path) as store:
        summary = export_bc_dataset(
            store, ["m"], tmp_path / "flagged", image_size_px=56,
            marks=[EpisodeMark(str(paths[1]), 1_700_001_000_000_000_000 + 2 * 10**8, "collision")],
        )  # fmt: skip
    assert summary.flagged_episodes == 1
    files = load_bc_dataset(tmp_path / "flagged")
    assert BCWindows(files, tiny_config()).episodes == [0, 2]
    assert BCWindows(files, tiny_config(), include_flagged=True).episodes == [0, 1, 2]


def test_export_refuses_a_non_empty_folder(tmp_path: Path, exported: Exported) -> None:
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "x").write_text("")
    with (
        Store.open(exported[2][0].parent / "store.sqlite") as store,
        pytest.raises(BCDatasetError, match=r"out: exists and is not empty"),
    ):
        export_bc_dataset(store, ["m"], tmp_path / "out")


def test_load_rejects_another_format_version(tmp_path: Path) -> None:
    (tmp_path / "info.json").write_text(json.dumps({"format_version": 99}))
    with pytest.raises(BCDatasetError, match=r"format_version=99, expected 1"):
        load_bc_dataset(tmp_path)


def test_windows_name_missing_cameras(exported: Exported) -> None:
    files = load_bc_dataset(exported[0])
    with pytest.raises(BCDatasetError, match=r"no images of camera\(s\) \['rear'\]"):
        BCWindows(files, tiny_config(cameras=("front", "rear")))


def test_export_fails_when_recording_lost_frames(tmp_path: Path) -> None:
    import shutil

    from bc_factories import ingest_drives, write_drive

    from topomap.errors import RecordingError

    robot = sim_robot()
    with Store.open(tmp_path / "s.sqlite") as store:
        (path,) = ingest_drives(store, tmp_path, robot, [Drive(ticks=15)])
        shutil.rmtree(path)
        write_drive(path, robot, Drive(ticks=15, gap_after_tick=3))
        with pytest.raises(RecordingError, match=r"camera 'left' .*found 5 of the 15 indexed"):
            export_bc_dataset(store, ["m"], tmp_path / "ds", image_size_px=56)


def test_past_action_dropout_hides_past_actions_of_some_windows(exported: Exported) -> None:
    files = load_bc_dataset(exported[0])
    windows = BCWindows(files, tiny_config(), past_action_dropout=0.5)
    hidden = [bool(windows[i]["past_action_is_pad"].all()) for i in range(10, 30)]
    assert 0 < sum(hidden) < len(hidden)
    for i, is_hidden in zip(range(10, 30), hidden, strict=True):
        if is_hidden:
            assert float(windows[i]["past_actions"].abs().max()) == 0.0
    assert hidden == [bool(windows[i]["past_action_is_pad"].all()) for i in range(10, 30)]
    item = windows.window(20, 3, hide_past_actions=True)
    assert bool(item["past_action_is_pad"].all()) and not bool(item["obs_is_pad"].any())


def test_min_goal_distance_draws_only_goals_beyond_it(exported: Exported) -> None:
    files = load_bc_dataset(exported[0])
    cfg = tiny_config()
    uniform = BCWindows(files, cfg)
    far = BCWindows(files, cfg, min_goal_m=0.5)
    near = [float(np.hypot(*uniform[i]["goal_robot"][:2].numpy())) for i in range(len(uniform))]
    assert min(near) < 0.5  # the uniform draw does give goals inside 0.5 m
    frames = files.frames
    for i in range(len(far)):
        t = int(far._times[i])
        stop = int(frames.spans[frames.episode_of[t], 1])
        # Brute force: every k whose future position is >= 0.5 m away.
        expected = [
            k
            for k in range(1, cfg.goal_horizon_steps + 1)
            if t + k < stop
            and math.dist(frames.positions[t + k, :2], frames.positions[t, :2]) >= 0.5
        ]
        assert far.goal_offsets(i).tolist() == expected
        item = far[i]
        if expected:
            assert int(item["goal_k"]) in expected
            assert float(np.hypot(*item["goal_robot"][:2].numpy())) >= 0.5 - 1e-6


def test_goal_noise_moves_only_the_horizontal_goal(exported: Exported) -> None:
    files = load_bc_dataset(exported[0])
    cfg = tiny_config()
    clean = BCWindows(files, cfg, seed=3)
    noisy = BCWindows(files, cfg, seed=3, goal_noise_m=0.3)
    moved = []
    for i in range(0, 40, 4):
        a, b = clean[i], noisy[i]
        assert int(a["goal_k"]) == int(b["goal_k"])  # the same k, drawn first
        shift = (b["goal_robot"] - a["goal_robot"]).numpy()
        assert abs(float(shift[2])) < 1e-6
        moved.append(float(np.hypot(*shift[:2])))
        assert torch.equal(a["actions"], b["actions"])
    assert 0.05 < float(np.mean(moved)) < 1.0


def test_detour_weight_draws_goals_reached_around_a_bend_more_often(exported: Exported) -> None:
    files = load_bc_dataset(exported[0])
    cfg = tiny_config(goal_horizon_steps=30)
    frames = files.frames
    travel = np.concatenate(
        [[0.0], np.cumsum(np.linalg.norm(np.diff(frames.positions[:, :2], axis=0), axis=1))]
    )
    # The test drive bends gently (arcs of 1 rad): a detour here is a path 2 % over the chord.
    plain = BCWindows(files, cfg, detour_ratio=1.02)
    weighted = BCWindows(files, cfg, detour_weight=20.0, detour_ratio=1.02)
    counts, expected_counts = [], []
    for windows, weight in ((plain, 0.0), (weighted, 20.0)):
        hits, mean_hits = 0, 0.0
        for i in range(len(windows)):
            t = int(windows._times[i])
            stop = int(frames.spans[frames.episode_of[t], 1])
            # Brute force: the path driven from t to t + k against the straight line.
            expected = []
            for k in range(1, min(30, stop - 1 - t) + 1):
                straight = math.dist(frames.positions[t + k, :2], frames.positions[t, :2])
                if straight >= 1.5 and travel[t + k] - travel[t] > 1.02 * straight:
                    expected.append(k)
            assert windows.detour_offsets(i).tolist() == expected
            hits += int(windows[i]["goal_k"]) in expected
            n, d = len(windows.goal_offsets(i)), len(expected)
            mean_hits += (1 + weight) * d / ((1 + weight) * d + n - d)
        counts.append(hits)
        expected_counts.append(mean_hits)
    assert 0 < counts[0] < counts[1]
    assert expected_counts[1] > expected_counts[0] + 8  # the weighting matters here
    for hits, mean_hits in zip(counts, expected_counts, strict=True):
        assert abs(hits - mean_hits) < 3 * max(mean_hits, 1.0) ** 0.5 + 1


def _tree(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def test_a_failed_export_leaves_no_folder_and_a_good_one_untouched(tmp_path: Path) -> None:
    from bc_factories import START_NS, ingest_drives, write_drive

    from topomap.errors import RecordingError

    robot = sim_robot()
    exports = tmp_path / "exports"
    second_drive = Drive(ticks=12, start_ns=START_NS + 10**12)
    with Store.open(tmp_path / "s.sqlite") as store:
        _, second = ingest_drives(store, tmp_path, robot, [Drive(ticks=12), second_drive])
        good = export_bc_dataset(store, ["m"], exports / "good", image_size_px=56).out_dir
        before = _tree(good)
        # The second recording loses frames after ingest: the export fails part-way, with the
        # first recording's frames already decoded into its folder.
        shutil.rmtree(second)
        write_drive(second, robot, replace(second_drive, gap_after_tick=3))
        done: list[int] = []
        with pytest.raises(RecordingError, match=r"camera 'left' .*found 4 of the 12 indexed"):
            export_bc_dataset(
                store, ["m"], exports / "new", image_size_px=56, on_progress=done.append
            )
        assert done == [12]
        (exports / "empty").mkdir()
        with pytest.raises(RecordingError):
            export_bc_dataset(store, ["m"], exports / "empty", image_size_px=56)
        with pytest.raises(BCDatasetError, match=r"good: exists and is not empty"):
            export_bc_dataset(store, ["m"], good, image_size_px=56)
    assert sorted(p.name for p in exports.iterdir()) == ["empty", "good"]
    assert list((exports / "empty").iterdir()) == []
    assert _tree(good) == before
    assert load_bc_dataset(good).frames.spans.tolist() == [[0, 12], [12, 24]]


def test_an_export_keeps_the_dataset_another_export_put_in_place_first(
    tmp_path: Path, exported: Exported
) -> None:
    root, _, paths = exported
    late = tmp_path / "late"
    before = _tree(root)

    def other_export_finishes(_: int) -> None:
        if not late.exists():
            shutil.copytree(root, late)

    with (
        Store.open(paths[0].parent / "store.sqlite") as store,
        pytest.raises(BCDatasetError, match=r"late: cannot put the new folder in place"),
    ):
        export_bc_dataset(store, ["m"], late, image_size_px=56, on_progress=other_export_finishes)
    assert _tree(late) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["late"]
