"""Normalisation statistics of a BC dataset: mean and std of what the policy sees."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from models.datasets.bc.files import FrameArrays
from models.datasets.bc.transforms import delta_pose_from_velocity, hindsight_goal
from models.policy.config import DELTA_POSE_DIM, GOAL_DIM

FloatArray = npt.NDArray[np.float64]


def compute_stats(frames: FrameArrays, dt_s: float, goal_horizon_steps: int) -> dict[str, object]:
    """Mean and std of the policy inputs: delta poses, actions and every hindsight goal."""
    deltas = delta_pose_from_velocity(frames.velocities[:, 0], frames.velocities[:, 1], dt_s)
    goals = []
    for start, stop in frames.spans.tolist():
        for t in range(start, stop - 1):
            ahead = frames.positions[t + 1 : min(stop, t + 1 + goal_horizon_steps)]
            goals.append(hindsight_goal(frames.positions[t], frames.orientations[t], ahead))
    goal_array = np.concatenate(goals) if goals else np.zeros((1, GOAL_DIM))

    def stat(values: FloatArray) -> dict[str, list[float]]:
        flat = values.reshape(len(values), -1) if len(values) else np.zeros((1, values.shape[-1]))
        return {"mean": flat.mean(0).tolist(), "std": np.maximum(flat.std(0), 1e-2).tolist()}

    return {
        "delta_pose": stat(deltas.reshape(-1, DELTA_POSE_DIM)),
        "action": stat(frames.actions),
        "goal": stat(goal_array),
    }
