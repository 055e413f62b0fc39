"""The 5 Hz runtime: encode-once history, same actions as the full window, radius, timeout."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from bc_factories import tiny_config

from models.backbones.small import SmallEncoder
from models.datasets.bc import delta_pose_from_velocity
from models.policy.controller import BCController, ControllerConfig, ControlStatus, Frame
from models.policy.network import build_backbone
from models.policy.policy import BCPolicy
from topomap.geometry.frames import make_transform, rotation_from_rpy


def make_controller(**config: float) -> BCController:
    cfg = tiny_config()
    policy = BCPolicy(cfg, build_backbone(cfg))
    return BCController(policy, ControllerConfig(**config))


def frame(i: int, x_m: float = 0.0) -> Frame:
    rng = np.random.default_rng(i)
    images = {
        c: rng.integers(0, 256, (56, 56, 3), dtype=np.uint8) for c in ("left", "front", "right")
    }
    T = make_transform(rotation_from_rpy(0.0, 0.0, 0.1 * i), np.array([x_m, 0.0, 0.0]))
    return Frame(images, T, v_mps=0.5, omega_radps=0.1 * (i % 3))


def test_runtime_encodes_each_frame_once() -> None:
    controller = make_controller()
    rows: list[int] = []
    backbone = controller.policy.network.encoder.backbone
    assert isinstance(backbone, SmallEncoder)
    hook = backbone.stem.register_forward_hook(lambda _m, inputs, _o: rows.append(len(inputs[0])))
    controller.set_goal(np.array([5.0, 0.0, 0.0]))
    for i in range(12):
        controller.step(frame(i))
    hook.remove()
    assert sum(rows) == 12 * 3 == controller.images_encoded
    assert len(controller.latencies_s) == 12


def test_runtime_action_equals_policy_on_the_full_window() -> None:
    controller = make_controller()
    policy = controller.policy
    goal = np.array([4.0, 1.0, 0.0])
    controller.set_goal(goal)
    frames = [frame(i) for i in range(7)]
    steps = [controller.step(f) for f in frames]
    # Naive reference: re-encode the last h frames and call the policy on images.
    h = policy.config.history_len
    window = frames[-h:]
    cams = ("left", "front", "right")
    images = torch.stack(
        [
            torch.from_numpy(np.stack([f.images[c] for c in cams]).transpose(0, 3, 1, 2))
            for f in window
        ]
    )[None]
    deltas = delta_pose_from_velocity(
        np.array([f.v_mps for f in window]), np.array([f.omega_radps for f in window]), 0.2
    ).reshape(1, h, 12)
    past = np.array([[s.v_mps, s.omega_radps] for s in steps[-h:-1]])[None]
    T = frames[-1].T_world_robot
    goal_robot = T[:3, :3].T @ (goal - T[:3, 3])
    obs = {
        "images": images,
        "delta_poses": torch.tensor(deltas, dtype=torch.float32),
        "past_actions": torch.tensor(past, dtype=torch.float32),
        "obs_is_pad": torch.zeros(1, h, dtype=torch.bool),
        "past_action_is_pad": torch.zeros(1, h - 1, dtype=torch.bool),
        "goal_robot": torch.tensor(goal_robot[None], dtype=torch.float32),
    }
    want = policy.predict_chunk(obs)[0, 0]
    assert steps[-1].v_mps == pytest.approx(float(want[0]), abs=1e-5)
    assert steps[-1].omega_radps == pytest.approx(float(want[1]), abs=1e-5)
    np.testing.assert_allclose(steps[-1].goal_robot, goal_robot, atol=1e-9)


def test_goal_reached_within_radius_stops_the_robot() -> None:
    controller = make_controller(goal_radius_m=0.5)
    controller.set_goal(np.array([3.0, 0.0, 0.0]))
    assert controller.step(frame(0, x_m=0.0)).status is ControlStatus.DRIVING
    step = controller.step(frame(1, x_m=2.6))
    assert step.status is ControlStatus.REACHED and (step.v_mps, step.omega_radps) == (0.0, 0.0)
    assert step.distance_m == pytest.approx(0.4)


def test_timeout_after_the_allowed_control_time() -> None:
    controller = make_controller(timeout_s=1.0)  # 5 steps at 5 Hz
    controller.set_goal(np.array([30.0, 0.0, 0.0]))
    statuses = [controller.step(frame(i)).status for i in range(7)]
    assert statuses == [ControlStatus.DRIVING] * 5 + [ControlStatus.TIMEOUT] * 2
    controller.set_goal(np.array([30.0, 0.0, 0.0]))
    assert controller.step(frame(8)).status is ControlStatus.DRIVING


def test_no_goal_means_no_motion() -> None:
    step = make_controller().step(frame(0))
    assert (
        step.status is ControlStatus.NO_GOAL and step.v_mps == 0.0 and math.isnan(step.distance_m)
    )


def test_chunk_blending_averages_what_recent_chunks_said_for_this_tick() -> None:
    controller = make_controller(chunk_blend_decay=0.5)
    controller.set_goal(np.array([5.0, 0.0, 0.0]))
    chunks, steps = [], []
    for i in range(3):
        steps.append(controller.step(frame(i)))
        assert controller.policy.last_chunk is not None
        chunks.append(controller.policy.last_chunk[0].numpy().astype(np.float64))
    # Tick 2: the newest chunk's first action, the previous chunk's second, the first's third.
    weights = np.exp(-0.5 * np.arange(3))
    want = (weights[:, None] * np.stack([chunks[2][0], chunks[1][1], chunks[0][2]])).sum(
        0
    ) / weights.sum()
    assert (steps[2].v_mps, steps[2].omega_radps) == pytest.approx(tuple(want), abs=1e-6)
    assert (steps[0].v_mps, steps[0].omega_radps) == pytest.approx(tuple(chunks[0][0]), abs=1e-6)
    # A new goal forgets the old chunks.
    controller.set_goal(np.array([0.0, 5.0, 0.0]))
    step = controller.step(frame(3))
    first = controller.policy.last_chunk
    assert first is not None
    assert step.v_mps == pytest.approx(float(first[0, 0, 0]), abs=1e-6)


def test_negative_chunk_blend_decay_is_refused() -> None:
    from topomap.errors import ConfigError

    with pytest.raises(ConfigError, match=r"chunk_blend_decay=-1.0 must be >= 0"):
        ControllerConfig(chunk_blend_decay=-1.0)
