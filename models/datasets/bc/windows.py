"""Hindsight training windows over the episodes of an exported BC folder (a torch Dataset)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import numpy.typing as npt
import torch

from models.datasets.bc.files import BCDatasetFiles
from models.datasets.bc.records import BCDatasetError
from models.datasets.bc.transforms import delta_pose_from_velocity, hindsight_goal
from models.policy.config import ACTION_DIM, DELTA_POSE_DIM, GOAL_DIM, BCConfig

FloatArray = npt.NDArray[np.float64]
DETOUR_RATIO = 1.1
"""A hindsight goal is a detour when the path driven to it is over this times the straight line."""
DETOUR_MIN_M = 1.5
"""... and it is at least this far (nearer goals are too short to tell a detour)."""


class BCWindows(torch.utils.data.Dataset[dict[str, torch.Tensor]]):
    """Hindsight training windows over some episodes of an exported folder.

    Item ``i`` is the window ending at the i-th usable time t (every tick with at least one
    tick after it in its episode). Its goal offset k is drawn from a generator seeded by
    (seed, epoch, i), so an epoch is reproducible and workers need no shared state; call
    :meth:`set_epoch` for fresh goals.

    With ``tokens`` (camera -> (N, P, C) patch tokens of a frozen backbone, one row per frame),
    items carry ``tokens`` (h, M, P, C) float32 instead of ``images``. With
    ``past_action_dropout`` p, a share p of the items (drawn with the goal offset) hide their past
    actions: zeroed and marked as padding, an augmentation against copying the last command.

    With ``min_goal_m`` > 0, k is drawn among the offsets whose future position lies at least
    that far (horizontally) from the robot at t, the way a deployed controller never sees a
    goal inside its arrival radius. Without it, a robot waiting or turning on the spot gives
    goals on top of itself labelled with whatever it did then, which teaches stopping near a
    goal; windows with no such offset in 1..l keep the uniform draw. With ``detour_weight`` w
    > 0, an offset whose driven path from t to t + k is over ``detour_ratio`` (default
    :data:`DETOUR_RATIO`) times the straight line to its goal, at least :data:`DETOUR_MIN_M`
    away, is drawn 1 + w times as often as the others: goals behind an obstacle, which the robot
    must drive around rather than toward. With ``goal_noise_m``
    > 0, Gaussian noise of that standard deviation moves the goal horizontally (x, y).

    Items (h = history_len, ℓ = action_horizon, S = image side, M = cameras):
        images (h, M, 3, S, S) uint8; obs_is_pad (h,) bool; delta_poses (h, 12) float32;
        past_actions (h - 1, 2); past_action_is_pad (h - 1,); goal_robot (3,) metres;
        goal_k () int64; actions (ℓ, 2); action_is_pad (ℓ,).
    """

    def __init__(
        self,
        files: BCDatasetFiles,
        config: BCConfig,
        episodes: Sequence[int] | None = None,
        *,
        include_flagged: bool = False,
        seed: int = 0,
        tokens: Mapping[str, npt.NDArray[np.float16]] | None = None,
        past_action_dropout: float = 0.0,
        min_goal_m: float = 0.0,
        goal_noise_m: float = 0.0,
        detour_weight: float = 0.0,
        detour_ratio: float = DETOUR_RATIO,
    ) -> None:
        missing = [c for c in config.cameras if c not in files.images]
        if missing:
            raise BCDatasetError(
                f"{files.root}: no images of camera(s) {missing}; has {sorted(files.images)}"
            )
        self.files = files
        self.config = config
        self.tokens = tokens
        self.past_action_dropout = past_action_dropout
        self.min_goal_m = min_goal_m
        self.goal_noise_m = goal_noise_m
        self.detour_weight = detour_weight
        self.detour_ratio = detour_ratio
        self.seed = seed
        self.epoch = 0
        chosen = range(files.num_episodes) if episodes is None else episodes
        self.episodes = [
            e for e in chosen if include_flagged or not bool(files.frames.is_flagged[e])
        ]
        times = [
            np.arange(files.frames.spans[e, 0], files.frames.spans[e, 1] - 1) for e in self.episodes
        ]
        self._times = np.concatenate(times) if times else np.zeros(0, np.int64)
        frames = files.frames
        steps_m = np.linalg.norm(np.diff(frames.positions[:, :2], axis=0), axis=1)
        self._travel_m = np.concatenate([[0.0], np.cumsum(steps_m)])  # (N,) path length so far
        self._deltas = delta_pose_from_velocity(
            frames.velocities[:, 0], frames.velocities[:, 1], 1.0 / files.fps
        ).reshape(-1, DELTA_POSE_DIM)

    def set_epoch(self, epoch: int) -> None:
        """Draw other hindsight goals from now on."""
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self._times)

    def goal_offsets(self, index: int) -> npt.NDArray[np.int64]:
        """The offsets k in 1..l (within the episode) whose goal is at least ``min_goal_m`` away.

        Returns:
            (K,) increasing offsets; empty when the robot stays that close for the whole horizon.
        """
        return self._goal_candidates(index)[0]

    def detour_offsets(self, index: int) -> npt.NDArray[np.int64]:
        """Those of :meth:`goal_offsets` whose driven path is a detour (see the class)."""
        offsets, is_detour = self._goal_candidates(index)
        return offsets[is_detour]

    def _goal_candidates(self, index: int) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.bool_]]:
        frames = self.files.frames
        t = int(self._times[index])
        stop = int(frames.spans[frames.episode_of[t], 1])
        end = min(stop, t + 1 + self.config.goal_horizon_steps)
        ahead = frames.positions[t + 1 : end, :2]
        straight_m = np.linalg.norm(ahead - frames.positions[t, :2], axis=1)  # (K,)
        driven_m = self._travel_m[t + 1 : end] - self._travel_m[t]  # (K,)
        keep = straight_m >= self.min_goal_m
        is_detour = (driven_m > self.detour_ratio * straight_m) & (straight_m >= DETOUR_MIN_M)
        return (np.nonzero(keep)[0] + 1).astype(np.int64), is_detour[keep]

    def window(
        self,
        index: int,
        k: int,
        *,
        hide_past_actions: bool = False,
        goal_offset_m: FloatArray | None = None,
    ) -> dict[str, torch.Tensor]:
        """The item of time ``index`` with goal offset ``k`` (clipped to the episode's end).

        With ``hide_past_actions`` every past action is zeroed and marked as padding;
        ``goal_offset_m`` (3,) is added to the goal (robot frame at t).
        """
        cfg = self.config
        frames = self.files.frames
        t = int(self._times[index])
        start, stop = frames.spans[frames.episode_of[t]].tolist()
        h, horizon = cfg.history_len, cfg.action_horizon
        history = np.arange(t - h + 1, t + 1)
        obs_is_pad = history < start
        history = np.maximum(history, start)
        past = np.arange(t - h + 1, t)
        past_is_pad = (past < start) | hide_past_actions
        past = np.maximum(past, start)
        future = np.arange(t, t + horizon)
        action_is_pad = future >= stop
        future = np.minimum(future, stop - 1)
        k = max(1, min(k, stop - 1 - t))
        goal = hindsight_goal(frames.positions[t], frames.orientations[t], frames.positions[t + k])
        if goal_offset_m is not None:
            goal = goal + goal_offset_m
        if self.tokens is not None:
            visual = {
                "tokens": torch.from_numpy(
                    np.stack(
                        [
                            np.stack([self.tokens[c][i] for c in cfg.cameras])
                            for i in history.tolist()
                        ]
                    ).astype(np.float32)
                )  # (h, M, P, C)
            }
        else:
            images = np.stack(
                [np.stack([self.files.images[c][i] for c in cfg.cameras]) for i in history.tolist()]
            )  # (h, M, S, S, 3)
            visual = {
                "images": torch.from_numpy(np.ascontiguousarray(images.transpose(0, 1, 4, 2, 3)))
            }
        deltas = self._deltas[history].copy()
        deltas[obs_is_pad] = 0.0
        past_actions = frames.actions[past].copy()
        past_actions[past_is_pad] = 0.0
        return {
            **visual,
            "obs_is_pad": torch.from_numpy(obs_is_pad),
            "delta_poses": torch.from_numpy(deltas.astype(np.float32)),
            "past_actions": torch.from_numpy(past_actions.astype(np.float32)).reshape(
                h - 1, ACTION_DIM
            ),
            "past_action_is_pad": torch.from_numpy(past_is_pad),
            "goal_robot": torch.from_numpy(goal.astype(np.float32)),
            "goal_k": torch.tensor(k, dtype=torch.int64),
            "actions": torch.from_numpy(frames.actions[future].astype(np.float32)),
            "action_is_pad": torch.from_numpy(action_is_pad),
        }

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        rng = np.random.default_rng([self.seed, self.epoch, index])
        k = int(rng.integers(1, self.config.goal_horizon_steps + 1))
        if self.min_goal_m > 0 or self.detour_weight > 0:
            offsets, is_detour = self._goal_candidates(index)
            if len(offsets):
                weights = 1.0 + self.detour_weight * is_detour
                k = int(rng.choice(offsets, p=weights / weights.sum()))
        hide = self.past_action_dropout > 0 and bool(rng.random() < self.past_action_dropout)
        noise = None
        if self.goal_noise_m > 0:
            noise = np.zeros(GOAL_DIM)
            noise[:2] = rng.normal(0.0, self.goal_noise_m, 2)
        return self.window(index, k, hide_past_actions=hide, goal_offset_m=noise)


def split_episodes_for_validation(
    files: BCDatasetFiles, val_fraction: float, seed: int
) -> tuple[list[int], list[int]]:
    """Whole episodes for training and validation (at least one each when there are two)."""
    episodes = np.arange(files.num_episodes)
    rng = np.random.default_rng(seed)
    rng.shuffle(episodes)
    n_val = round(val_fraction * len(episodes))
    if val_fraction > 0 and len(episodes) >= 2:
        n_val = max(1, n_val)
    return sorted(episodes[n_val:].tolist()), sorted(episodes[:n_val].tolist())
