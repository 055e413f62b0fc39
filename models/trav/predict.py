"""Scoring with a trained Trav_θ: images, goals and whole maps, with per-image caches.

A map is scored once per image, not once per edge: the backbone tokens and the 1x1 convs' (2560,)
output of each image are computed (or read from the caches), the image half of the MLP's first
layer is applied once per image, and each (image, goal) pair then costs only the goal half and
the rest of the MLP. Edge probabilities follow Definition 2: the maximum over every image of
either end that sees the other end.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
import numpy.typing as npt
import torch
from torch import nn

from models.backbones.base import NUM_PATCHES, PatchEncoder, weights_digest
from models.datasets.trav import TravIndex
from models.features import FeatureCache, cached_tokens, encode_images, tokens_namespace
from models.trav.checkpoint import load_trav_checkpoint
from models.trav.config import Precision
from models.trav.evaluate import MapEvaluation, evaluate_samples
from models.trav.network import TRAVERSABLE_CLASS, TravModel, encode_goal
from topomap.model import combine_image_probabilities

logger = logging.getLogger(__name__)

_PAIR_CHUNK = 16384
"""Pairs per step: small enough that a chunk's activations stay in cache."""


@dataclass(frozen=True, slots=True)
class MapPrediction:
    """Trav_θ's probabilities for one map."""

    edge_probabilities: dict[int, float]
    """Edge index -> probability traversable (edges seen in at least one image)."""
    image_probabilities: list[tuple[int, str, int, float]]
    """(viewer node, camera, target node, probability) per sighting (Definition 1)."""


class TravPredictor:
    """The inference contract of Trav_θ."""

    def __init__(
        self,
        model: TravModel,
        *,
        cache_root: Path | None = None,
        precision: Precision = Precision.BF16,
        batch_size: int = 16,
    ) -> None:
        self.model = model.eval()
        self.cache_root = cache_root
        self.precision = precision
        self.batch_size = batch_size
        self.digest = weights_digest(model)

    @classmethod
    def from_checkpoint(
        cls,
        path: Path,
        *,
        backbone_weights: Path | None = None,
        cache_root: Path | None = None,
        precision: Precision = Precision.BF16,
    ) -> TravPredictor:
        """Load a checkpoint folder (see :func:`models.trav.checkpoint.load_trav_checkpoint`)."""
        loaded = load_trav_checkpoint(path, backbone_weights=backbone_weights)
        return cls(loaded.model, cache_root=cache_root, precision=precision)

    @property
    def encoder(self) -> PatchEncoder:
        """The model's backbone."""
        return cast(PatchEncoder, self.model.backbone)

    def predict(self, images: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Probability traversable of (image, goal) pairs.

        Args:
            images: (B, 3, 224, 224) RGB in [0, 1].
            goal: (B, W) encoded goals (:func:`models.trav.network.encode_goal`).

        Returns:
            (B,) probabilities.
        """
        tokens = encode_images(self.encoder, images, self.precision)
        with torch.no_grad():
            logits = self.model.head(tokens, goal)
        return torch.softmax(logits, dim=1)[:, TRAVERSABLE_CLASS]

    def reduced_features(
        self, shas: Sequence[str], load_image: Callable[[str], npt.NDArray[np.uint8]]
    ) -> torch.Tensor:
        """The (2560,) conv output of each image, from the caches where possible.

        Args:
            shas: Image content hashes.
            load_image: sha -> (224, 224, 3) RGB uint8, for images not cached.

        Returns:
            (N, 2560) float32.
        """
        if self.cache_root is None:
            out = []
            for start in range(0, len(shas), self.batch_size):
                batch = [load_image(s) for s in shas[start : start + self.batch_size]]
                images = torch.from_numpy(np.stack(batch)).permute(0, 3, 1, 2).float() / 255.0
                with torch.no_grad():
                    tokens = encode_images(self.encoder, images, self.precision)
                    out.append(self.model.head.reduce_tokens(tokens))
            return torch.cat(out) if out else torch.zeros(0, self.model.config.flat_dim)
        reduced_cache = FeatureCache(self.cache_root, f"reduced-{self.digest}")
        found = {s: reduced_cache.get(s) for s in dict.fromkeys(shas)}
        missing = [s for s, array in found.items() if array is None]
        if missing:
            tokens_cache = FeatureCache(self.cache_root, tokens_namespace(self.encoder))
            tokens = cached_tokens(
                self.encoder,
                tokens_cache,
                missing,
                load_image,
                precision=self.precision,
                batch_size=self.batch_size,
            )
            with torch.no_grad():
                reduced = self.model.head.reduce_tokens(tokens.float()).numpy()
            for sha, row in zip(missing, reduced, strict=True):
                reduced_cache.put(sha, row)
                found[sha] = row.astype(np.float16)
        return torch.from_numpy(np.stack([cast(np.ndarray, found[s]) for s in shas])).float()

    def score_pairs(
        self, reduced: torch.Tensor, image_index: torch.Tensor, goal: torch.Tensor
    ) -> torch.Tensor:
        """Probabilities of many (image, goal) pairs from per-image features.

        Args:
            reduced: (N, 2560) from :meth:`reduced_features`.
            image_index: (P,) row of ``reduced`` for each pair.
            goal: (P, W) encoded goals.

        Returns:
            (P,) probabilities (the MLP in bf16 autocast when the predictor's precision is
            bf16: about 4x faster on CPUs with AMX, probabilities within ~1e-2 of fp32).
        """
        head = self.model.head
        dtype = torch.bfloat16 if self.precision is Precision.BF16 else torch.float32
        linears = [m for m in head.mlp if isinstance(m, nn.Linear)]
        out = torch.empty(len(image_index))
        with torch.no_grad():
            projected = head.project_images(reduced).to(dtype)  # (N, H)
            _, goal_part, pooled_part = head.first_layer_weights()
            goal_weight = goal_part.T.to(dtype).contiguous()
            pooled_weight = pooled_part.T.to(dtype).contiguous()
            # per image, what goal pooling reads: (N, 836, 10) for 3 x 3; pairs then only gather
            tables = head.pooling_tables(reduced) if head.has_goal_pooling else None
            layers = [(m.weight.T.to(dtype).contiguous(), m.bias.to(dtype)) for m in linears[1:]]
            # A patch-depth goal is one-hot (its depth at one patch), maybe followed by the
            # target kind: its share of the first layer is one row of the weights, scaled (and
            # the kind's row, scaled), instead of a (256 x H) product.
            has_kind = head.has_target_kind
            patch_goal_width = NUM_PATCHES + int(has_kind)
            is_one_hot = goal.shape[1] == goal_weight.shape[0] == patch_goal_width and bool(
                (goal[:, :NUM_PATCHES] != 0).sum(dim=1).le(1).all()
            )
            for start in range(0, len(image_index), _PAIR_CHUNK):
                stop = start + _PAIR_CHUNK
                x = projected[image_index[start:stop]]  # (chunk, H), a fresh copy
                chunk_goal = goal[start:stop]
                if is_one_hot:
                    patch = head.goal_patch(chunk_goal)
                    depth = chunk_goal.gather(1, patch[:, None]).to(dtype)  # (chunk, 1)
                    x.add_(goal_weight.index_select(0, patch) * depth)
                    if has_kind:  # a rank-1 update: (chunk, 1) kinds times the kind's row
                        x.addmm_(chunk_goal[:, NUM_PATCHES:].to(dtype), goal_weight[NUM_PATCHES:])
                else:
                    x.addmm_(chunk_goal.to(dtype), goal_weight)
                if tables is not None:
                    pooled = head.pool_from_tables(
                        tables, image_index[start:stop], goal[start:stop]
                    )  # (chunk, 110)
                    x.addmm_(pooled.to(dtype), pooled_weight)
                for weight, bias in layers:
                    x = torch.addmm(bias, x.relu_(), weight)
                out[start:stop] = torch.softmax(x.float(), dim=1)[:, TRAVERSABLE_CLASS]
        return out


def combine_edges(
    edge_of_pair: npt.NDArray[np.int64], probabilities: npt.NDArray[np.float64]
) -> dict[int, float]:
    """Definition 2: edge index -> the maximum probability over its image-level pairs.

    The rule is :func:`topomap.model.combine_image_probabilities`'s.
    """
    edges, best = combine_image_probabilities(edge_of_pair, probabilities)
    return dict(zip(edges.tolist(), best.tolist(), strict=True))


def encode_goals_array(
    goal_camera_m: npt.NDArray[np.float64],
    pixel_uv: npt.NDArray[np.float64],
    image_wh: npt.NDArray[np.float64],
    target_is_frontier: npt.NDArray[np.bool_],
    predictor: TravPredictor,
) -> torch.Tensor:
    """(P, W) encoded goals of numpy inputs, as the predictor's model takes them.

    ``target_is_frontier`` (P,) enters only a model with ``TravConfig.has_target_kind`` (see
    :func:`encode_goal`).
    """
    config = predictor.model.config
    return encode_goal(
        torch.from_numpy(goal_camera_m),
        torch.from_numpy(pixel_uv),
        torch.from_numpy(image_wh),
        config.goal_encoding,
        torch.from_numpy(np.asarray(target_is_frontier, dtype=bool))
        if config.has_target_kind
        else None,
    )


def score_index(predictor: TravPredictor, index: TravIndex) -> npt.NDArray[np.float64]:
    """(S,) probability traversable of each sample of an exported dataset (no augmentation)."""
    shas = index.columns["image_sha256"].tolist()
    unique = list(dict.fromkeys(shas))
    position = {s: i for i, s in enumerate(unique)}
    reduced = predictor.reduced_features(unique, index.load_image)
    cols = index.columns
    goal = encode_goals_array(
        np.stack([cols["goal_x_m"], cols["goal_y_m"], cols["goal_z_m"]], 1).astype(np.float64),
        np.stack([cols["u_px"], cols["v_px"]], 1).astype(np.float64),
        np.stack([cols["camera_width_px"], cols["camera_height_px"]], 1).astype(np.float64),
        cols["target_is_frontier"].astype(bool),
        predictor,
    )
    image_index = torch.tensor([position[s] for s in shas], dtype=torch.int64)
    probs: npt.NDArray[np.float64] = (
        predictor.score_pairs(reduced, image_index, goal).numpy().astype(np.float64)
    )
    return probs


def evaluate_index(
    predictor: TravPredictor, index: TravIndex, name: str, threshold: float = 0.5
) -> MapEvaluation:
    """Image- and edge-level metrics of a model on (a selection of) an exported dataset."""
    probs = score_index(predictor, index)
    return evaluate_samples(
        name,
        index.columns["edge_index"].astype(np.int64),
        index.columns["label"].astype(np.int64),
        probs,
        threshold,
        index.columns["target_is_frontier"].astype(bool),
    )
