"""Control-step latency of π_θ: encode-once controller vs naive re-encoding of the history.

Run by hand:  .venv/bin/python benchmarks/bench_bc.py [--steps 40] [--no-vit] [--model DIR]

For the small backbone and the ViT-S/14 architecture (weights are random: only the timing
matters, nothing here claims DINOv2 features), in fp32 and bf16 autocast, it times

* controller: :class:`BCController.step` (3 new images encoded, h x 3 codes reused, fusion);
* naive: the same policy called on the images of the whole h-step window every step
  (h x 3 images encoded per step),

and prints p50 / p95 per step and the naive / controller ratio. Target: p95 < 100 ms with the
small backbone on this CPU. ``--model DIR`` times a trained checkpoint (its own image size and
widths, e.g. ``runs/bc-final``) in fp32 and bf16 as well, next to the default configs.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from models.backbones.dinov2 import DinoV2Encoder
from models.policy.config import DINOV2_IMAGE_PX, BCConfig
from models.policy.controller import BCController, Frame
from models.policy.network import build_backbone
from models.policy.policy import BCPolicy, load_policy


def frames(n: int, size: int) -> list[Frame]:
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        images = {
            c: rng.integers(0, 256, (size, size, 3), dtype=np.uint8)
            for c in ("left", "front", "right")
        }
        T = np.eye(4)
        T[0, 3] = 0.1 * i
        out.append(Frame(images, T, 0.5, 0.1))
    return out


def time_controller(policy: BCPolicy, inputs: list[Frame]) -> np.ndarray:
    controller = BCController(policy)
    controller.set_goal(np.array([50.0, 0.0, 0.0]))
    for f in inputs[:3]:
        controller.step(f)  # warm-up
    controller.latencies_s.clear()
    for f in inputs[3:]:
        controller.step(f)
    return np.array(controller.latencies_s) * 1e3


def time_naive(policy: BCPolicy, inputs: list[Frame]) -> np.ndarray:
    cfg = policy.config
    h = cfg.history_len
    out = []
    for i in range(3, len(inputs)):
        window = inputs[max(0, i - h + 1) : i + 1]
        window = [window[0]] * (h - len(window)) + window
        started = time.perf_counter()
        images = torch.stack(
            [
                torch.from_numpy(
                    np.stack([f.images[c] for c in cfg.cameras]).transpose(0, 3, 1, 2).copy()
                )
                for f in window
            ]
        )[None]
        obs = {
            "images": images,
            "delta_poses": torch.zeros(1, h, 12),
            "past_actions": torch.zeros(1, h - 1, 2),
            "obs_is_pad": torch.zeros(1, h, dtype=torch.bool),
            "past_action_is_pad": torch.zeros(1, h - 1, dtype=torch.bool),
            "goal_robot": torch.tensor([[5.0, 0.0, 0.0]]),
        }
        policy.select_action(obs)
        out.append((time.perf_counter() - started) * 1e3)
    return np.array(out)


def report(name: str, ctrl: np.ndarray, naive: np.ndarray) -> None:
    """Print p50 / p95 of both ways and their ratio."""
    c50, c95 = np.percentile(ctrl, [50, 95])
    n50, n95 = np.percentile(naive, [50, 95])
    print(
        f"{name:>26}: controller p50 {c50:7.1f} ms p95 {c95:7.1f} ms | naive p50 {n50:7.1f} ms "
        f"p95 {n95:7.1f} ms | naive/controller p50 {n50 / c50:4.1f}x  ({len(ctrl)} steps)"
    )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--no-vit", action="store_true")
    parser.add_argument("--model", type=Path, help="also time this BC checkpoint folder")
    args = parser.parse_args()
    torch.manual_seed(0)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    setups = [("small", 64)]
    if not args.no_vit:
        setups.append(("dinov2-s14", 384))
    cases: list[tuple[str, BCPolicy]] = []
    if args.model is not None:
        trained = load_policy(args.model)
        for precision in ("fp32", "bf16"):
            policy = BCPolicy(
                replace(trained.config, precision=precision), trained.network.encoder.backbone
            )
            policy.network.load_state_dict(trained.network.state_dict())
            cases.append(
                (
                    f"{args.model.name} ({trained.config.image_size_px} px) {precision}",
                    policy.eval(),
                )
            )
    for name, policy in cases:
        inputs = frames(args.steps + 3, policy.config.image_size_px)
        report(name, time_controller(policy, inputs), time_naive(policy, inputs))
    for backbone, embed_dim in setups:
        for precision in ("fp32", "bf16"):
            size = DINOV2_IMAGE_PX if backbone == "dinov2-s14" else BCConfig().image_size_px
            cfg = BCConfig(
                backbone=backbone, embed_dim=embed_dim, precision=precision, image_size_px=size
            )
            net = DinoV2Encoder() if backbone == "dinov2-s14" else build_backbone(cfg)
            policy = BCPolicy(cfg, net).eval()
            steps = args.steps if backbone == "small" else max(8, args.steps // 4)
            inputs = frames(steps + 3, cfg.image_size_px)
            name = f"{backbone} ({cfg.image_size_px} px) {precision}"
            report(name, time_controller(policy, inputs), time_naive(policy, inputs))


if __name__ == "__main__":
    main()
