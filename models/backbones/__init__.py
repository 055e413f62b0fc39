"""Image backbones behind the PatchEncoder protocol."""

from models.backbones.base import IMAGE_SIZE_PX, NUM_PATCHES, PATCH_GRID, PatchEncoder
from models.backbones.dinov2 import DinoV2Encoder, load_dinov2, official_from_hf
from models.backbones.small import SmallEncoder

__all__ = [
    "IMAGE_SIZE_PX",
    "NUM_PATCHES",
    "PATCH_GRID",
    "DinoV2Encoder",
    "PatchEncoder",
    "SmallEncoder",
    "load_dinov2",
    "official_from_hf",
]
