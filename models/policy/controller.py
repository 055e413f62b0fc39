"""The 5 Hz runtime of π_θ: history keeping, encode-once image codes, goal radius and timeout.

Each call of :meth:`BCController.step` takes one new frame (the M camera images, the pose and the
measured velocities), encodes its M images once, keeps the code for the h steps the frame stays
in the window, and returns a_t, the first action of the chunk predicted from the window.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum
from typing import cast

import numpy as np
import numpy.typing as npt
import torch

from models.datasets.bc import delta_pose_from_velocity, resize_image
from models.policy.config import ACTION_DIM, DELTA_POSE_DIM
from models.policy.policy import BCPolicy, autocast_context
from topomap.errors import ConfigError
from topomap.geometry.frames import invert_transform

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    """When a goal counts as reached or given up."""

    goal_radius_m: float = 0.5
    """The goal is reached when base_link is this close to it (horizontal distance)."""
    timeout_s: float = 30.0
    """Control time allowed per goal."""
    chunk_blend_decay: float | None = None
    """None executes the first action of the newest chunk. A number blends, as ACT's temporal
    ensembling does, the actions that the last ℓ chunks predicted for this tick, the chunk
    predicted ``i`` ticks ago weighted ``exp(-chunk_blend_decay * i)`` (0: a plain mean)."""

    def __post_init__(self) -> None:
        if not (self.goal_radius_m > 0 and self.timeout_s > 0):
            raise ConfigError(
                f"ControllerConfig goal_radius_m={self.goal_radius_m} and timeout_s="
                f"{self.timeout_s} must be positive"
            )
        decay = self.chunk_blend_decay
        if decay is not None and not (math.isfinite(decay) and decay >= 0):
            raise ConfigError(f"ControllerConfig.chunk_blend_decay={decay!r} must be >= 0")


class ControlStatus(Enum):
    """Where the controller stands with its goal."""

    DRIVING = "driving"
    REACHED = "reached"
    TIMEOUT = "timeout"
    NO_GOAL = "no-goal"


@dataclass(frozen=True, slots=True)
class Frame:
    """One control tick's inputs."""

    images: Mapping[str, npt.NDArray[np.uint8]]
    """Camera name -> (H, W, 3) RGB."""
    T_world_robot: FloatArray
    """(4, 4) pose of base_link in the map frame."""
    v_mps: float
    """Measured forward speed."""
    omega_radps: float
    """Measured yaw rate."""


@dataclass(frozen=True, slots=True)
class ControlStep:
    """What one control tick decided."""

    v_mps: float
    omega_radps: float
    status: ControlStatus
    distance_m: float
    """Horizontal distance to the goal before acting."""
    goal_robot: FloatArray
    """(3,) the goal in the robot frame."""
    latency_s: float
    """Wall time of the step: encoding, fusion and bookkeeping."""


class BCController:
    """Drives π_θ at the control rate toward one goal at a time."""

    def __init__(self, policy: BCPolicy, config: ControllerConfig | None = None) -> None:
        self.policy = policy.eval()
        self.config = config or ControllerConfig()
        cfg = policy.config
        self._h = cfg.history_len
        self._codes: deque[torch.Tensor] = deque(maxlen=self._h)  # each (M, D)
        self._deltas: deque[FloatArray] = deque(maxlen=self._h)  # each (12,)
        self._actions: deque[FloatArray] = deque(maxlen=max(1, self._h - 1))  # each (2,)
        self._chunks: deque[FloatArray] = deque(maxlen=cfg.action_horizon)  # each (ℓ, 2)
        self.goal_world: FloatArray | None = None
        self.steps_on_goal = 0
        self.images_encoded = 0
        """Images that went through the encoder since construction (M per step)."""
        self.latencies_s: list[float] = []

    def reset(self) -> None:
        """Forget the history (new episode, e.g. after the robot was moved)."""
        self._codes.clear()
        self._deltas.clear()
        self._actions.clear()
        self._chunks.clear()
        self.policy.reset()

    def set_goal(self, goal_world: FloatArray, *, keep_history: bool = True) -> None:
        """Drive to ``goal_world`` (3,) map-frame metres from now on; restarts the timeout."""
        self.goal_world = np.asarray(goal_world, dtype=np.float64).reshape(3)
        self.steps_on_goal = 0
        self.policy.reset()
        self._chunks.clear()
        if not keep_history:
            self.reset()

    def encode_frame(self, images: Mapping[str, npt.NDArray[np.uint8]]) -> torch.Tensor:
        """(M, D) codes of one frame's images, in the config's camera order."""
        cfg = self.policy.config
        missing = [c for c in cfg.cameras if c not in images]
        if missing:
            raise ConfigError(f"frame lacks camera(s) {missing}; it has {sorted(images)}")
        stacked = np.stack([resize_image(images[c], cfg.image_size_px) for c in cfg.cameras])
        pixels = torch.from_numpy(np.ascontiguousarray(stacked.transpose(0, 3, 1, 2)))
        with torch.no_grad(), autocast_context(cfg.precision):
            codes = self.policy.network.encode_images(pixels)
        self.images_encoded += len(cfg.cameras)
        return codes.to(torch.float32)

    def _window(self, goal_robot: FloatArray) -> dict[str, torch.Tensor]:
        h = self._h
        n = len(self._codes)
        pad = h - n
        codes = torch.stack(list(self._codes))  # (n, M, D)
        codes = torch.cat([codes[:1].expand(pad, -1, -1), codes]) if pad else codes
        deltas = np.zeros((h, DELTA_POSE_DIM))
        deltas[pad:] = np.stack(list(self._deltas))
        n_past = min(len(self._actions), h - 1)
        past = np.zeros((h - 1, ACTION_DIM))
        if n_past:
            past[h - 1 - n_past :] = np.stack(list(self._actions)[-n_past:])
        obs_is_pad = np.arange(h) < pad
        past_is_pad = np.arange(h - 1) < (h - 1 - n_past)
        return {
            "codes": codes[None],
            "delta_poses": torch.from_numpy(deltas.astype(np.float32))[None],
            "past_actions": torch.from_numpy(past.astype(np.float32))[None],
            "obs_is_pad": torch.from_numpy(obs_is_pad)[None],
            "past_action_is_pad": torch.from_numpy(past_is_pad)[None],
            "goal_robot": torch.from_numpy(goal_robot.astype(np.float32))[None],
        }

    def step(self, frame: Frame) -> ControlStep:
        """Take one frame, return a_t (zero once the goal is reached, timed out, or unset)."""
        started = time.perf_counter()
        cfg = self.policy.config
        self._codes.append(self.encode_frame(frame.images))
        delta = delta_pose_from_velocity(
            np.array([frame.v_mps]), np.array([frame.omega_radps]), cfg.period_s
        )
        self._deltas.append(delta.reshape(DELTA_POSE_DIM))
        if self.goal_world is None:
            return self._finish(started, 0.0, 0.0, ControlStatus.NO_GOAL, math.nan, np.zeros(3))
        T_robot_world = invert_transform(frame.T_world_robot)
        goal_robot = T_robot_world[:3, :3] @ self.goal_world + T_robot_world[:3, 3]
        distance = float(np.hypot(*(self.goal_world[:2] - frame.T_world_robot[:2, 3])))
        if distance <= self.config.goal_radius_m:
            return self._finish(started, 0.0, 0.0, ControlStatus.REACHED, distance, goal_robot)
        if self.steps_on_goal * cfg.period_s >= self.config.timeout_s:
            return self._finish(started, 0.0, 0.0, ControlStatus.TIMEOUT, distance, goal_robot)
        action = self.policy.select_action(self._window(goal_robot))[0].numpy().astype(np.float64)
        if self.config.chunk_blend_decay is not None and self.policy.last_chunk is not None:
            action = self._blend(self.policy.last_chunk[0].numpy().astype(np.float64))
        self.steps_on_goal += 1
        return self._finish(
            started, float(action[0]), float(action[1]), ControlStatus.DRIVING, distance,
            goal_robot,
        )  # fmt: skip

    def _blend(self, chunk: FloatArray) -> FloatArray:
        """(2,) this tick's action, blended over the chunks of the last ℓ ticks.

        ``chunk`` (ℓ, 2) is the newest; chunks of an earlier goal were dropped by
        :meth:`set_goal`.
        """
        self._chunks.append(chunk)
        decay = cast(float, self.config.chunk_blend_decay)
        ages = np.arange(len(self._chunks))  # 0 = the newest chunk
        actions = np.stack([c[age] for age, c in zip(ages, reversed(self._chunks), strict=True)])
        weights = np.exp(-decay * ages)
        return cast(FloatArray, (weights[:, None] * actions).sum(0) / weights.sum())

    def _finish(
        self, started: float, v: float, omega: float, status: ControlStatus, distance: float,
        goal_robot: FloatArray,
    ) -> ControlStep:  # fmt: skip
        if self._h > 1:
            self._actions.append(np.array([v, omega]))
        latency = time.perf_counter() - started
        self.latencies_s.append(latency)
        return ControlStep(v, omega, status, distance, goal_robot, latency)
