"""Trav_θ scoring speed: edges per second from the per-image caches vs recomputing per edge.

Run by hand: ``.venv/bin/python benchmarks/bench_trav.py [--images 64] [--pairs 200000]``.
DINOv2 ViT-S/14 with random weights (same cost as the real ones) and the paper's head
(hidden 512, 2 hidden layers, patch-depth goals). Timed in the same run:

* cache:   2560-d conv output per image read from the on-disk cache, then per pair only the goal
           half of the MLP's first layer and the rest of the MLP (``TravPredictor.score_pairs``);
* pooled:  the same with the ``train trav`` default head (goal pooling, no flat features, the
           target kind): per pair also 110 features gathered from per-image tables;
* tokens:  the head on cached backbone tokens, once per pair (1x1 convs recomputed per pair);
* full:    backbone + head per pair (no cache at all), bf16 autocast;
* and the backbone alone in fp32 vs bf16 autocast (images/s, batch 16).

Measured 2026-12-15, 2 threads, load 4-6 from other jobs: cache 131,580 edges/s (target met),
pooled 87,415 edges/s (ratio pooled/cache 0.66x: the 100k target was missed by the goal-pooling
head; per pair it also gathers 110 features and multiplies them into the 512 hidden units).
Then a patch-depth goal, one-hot, became one scaled weight row per pair instead of a 256 x 512
product (``score_pairs``); same machine, two simulations running beside it: cache 196,114
edges/s, pooled 143,595 edges/s (0.73x), both targets met. With the target kind in the default
head (one more goal input, a rank-1 update per chunk), on an idle machine: cache 375,626
edges/s, pooled 251,007 edges/s (0.67x); backbone bf16 2.80x fp32.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from models.backbones.dinov2 import DinoV2Encoder
from models.features import FeatureCache, encode_images
from models.trav.config import PAPER_HEAD, Precision, TravConfig
from models.trav.network import TravModel
from models.trav.predict import TravPredictor


def _timed(fn, repeat: int = 1) -> float:  # type: ignore[no-untyped-def]
    best = float("inf")
    for _ in range(repeat):
        began = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - began)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=64)
    parser.add_argument("--pairs", type=int, default=200_000)
    parser.add_argument("--full-pairs", type=int, default=16)
    args = parser.parse_args()
    torch.manual_seed(0)
    encoder = DinoV2Encoder().eval()
    with torch.no_grad():
        for p in encoder.parameters():
            p.normal_(0.0, 0.02)
    model = TravModel(TravConfig(**PAPER_HEAD), encoder).eval()
    rng = np.random.default_rng(0)
    goals = torch.from_numpy(rng.uniform(0, 3, (args.pairs, 256)).astype(np.float32))
    image_of = torch.from_numpy(rng.integers(0, args.images, args.pairs))
    images = torch.rand((16, 3, 224, 224))
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")

    fp32 = _timed(lambda: encode_images(encoder, images, Precision.FP32))
    bf16 = _timed(lambda: encode_images(encoder, images, Precision.BF16))
    print(f"backbone fp32: {16 / fp32:8.1f} images/s")
    print(f"backbone bf16: {16 / bf16:8.1f} images/s   ratio bf16/fp32 {fp32 / bf16:.2f}x")

    tokens = torch.randn((args.images, 256, 384)).half()
    with tempfile.TemporaryDirectory() as tmp:
        predictor = TravPredictor(model, cache_root=Path(tmp))
        cache = FeatureCache(Path(tmp), f"reduced-{predictor.digest}")
        with torch.no_grad():
            reduced = model.head.reduce_tokens(tokens.float()).numpy()
        shas = [f"{i:064x}" for i in range(args.images)]
        for sha, row in zip(shas, reduced, strict=True):
            cache.put(sha, row)

        def from_cache() -> None:
            features = predictor.reduced_features(shas, lambda sha: np.zeros(0, np.uint8))
            predictor.score_pairs(features, image_of, goals)

        cached_s = _timed(from_cache, repeat=3)
    cached_rate = args.pairs / cached_s
    print(f"cache:  {cached_rate:12,.0f} edges/s  ({args.pairs:,} pairs, {args.images} images)")

    # the head `topomap train trav` trains by default: goal pooling and the target kind
    pooled_model = TravModel(TravConfig(), encoder).eval()
    pooled_predictor = TravPredictor(pooled_model)
    with torch.no_grad():
        pooled_reduced = pooled_model.head.reduce_tokens(tokens.float())
    # patch-depth goals as the data has them: one patch holds the depth; a third of the
    # targets are frontier nodes
    one_hot = torch.zeros((args.pairs, 257))
    one_hot[torch.arange(args.pairs), goals.argmax(1)] = goals.amax(1)
    one_hot[:, 256] = torch.from_numpy(rng.random(args.pairs) < 1 / 3).float()
    pooled_s = _timed(
        lambda: pooled_predictor.score_pairs(pooled_reduced, image_of, one_hot), repeat=3
    )
    pooled_rate = args.pairs / pooled_s
    print(
        f"pooled: {pooled_rate:12,.0f} edges/s  ratio pooled/cache {pooled_rate / cached_rate:.2f}x"
    )

    n_tok = min(args.pairs, 4096)

    def from_tokens() -> None:
        with torch.no_grad():
            for start in range(0, n_tok, 512):
                rows = image_of[start : start + 512]
                model.head(tokens[rows].float(), goals[start : start + 512])

    tokens_rate = n_tok / _timed(from_tokens, repeat=2)
    print(
        f"tokens: {tokens_rate:12,.0f} edges/s  ratio cache/tokens {cached_rate / tokens_rate:.0f}x"
    )

    n_full = args.full_pairs
    full_images = torch.rand((n_full, 3, 224, 224))

    def full() -> None:
        predictor.predict(full_images, goals[:n_full])

    full_rate = n_full / _timed(full)
    print(f"full:   {full_rate:12,.1f} edges/s  ratio cache/full {cached_rate / full_rate:,.0f}x")
    print(f"target >= 100,000 edges/s from the cache: {'met' if cached_rate >= 1e5 else 'MISSED'}")
    met = "met" if pooled_rate >= 1e5 else "MISSED"
    print(f"target >= 100,000 edges/s from the cache, goal-pooling head: {met}")


if __name__ == "__main__":
    main()
