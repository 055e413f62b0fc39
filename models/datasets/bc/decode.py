"""Camera frames of a recording, decoded and resized into the BC dataset's image arrays."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Protocol, cast

import cv2
import numpy as np
import numpy.typing as npt

from topomap.errors import RecordingError
from topomap.ingest import messages as m
from topomap.ingest.images import (
    ImageDecodeError,
    decode_compressed_image,
    decode_raw_image,
    parse_compressed_format,
)
from topomap.ingest.recording import Recording


class _Image(Protocol):
    encoding: str
    width: int
    height: int
    step: int
    is_bigendian: int
    data: npt.NDArray[np.uint8]


class _Compressed(Protocol):
    format: str
    data: npt.NDArray[np.uint8]


def _decode(msgtype: str, message: object) -> npt.NDArray[np.uint8]:
    if msgtype == m.IMAGE:
        image = cast(_Image, message)
        pixels = decode_raw_image(
            image.encoding, image.width, image.height, image.step, image.data.tobytes(),
            is_bigendian=image.is_bigendian,
        )  # fmt: skip
    else:
        compressed = cast(_Compressed, message)
        pixels = decode_compressed_image(
            parse_compressed_format(compressed.format), compressed.data.tobytes()
        )
    rgb: npt.NDArray[np.uint8] = (
        pixels.astype(np.uint8) if pixels.dtype == np.uint8 else (pixels // 257).astype(np.uint8)
    )
    if rgb.ndim == 2:
        rgb = np.repeat(rgb[..., None], 3, axis=2)
    return rgb


def resize_image(pixels: npt.NDArray[np.uint8], size_px: int) -> npt.NDArray[np.uint8]:
    """(H, W, 3) RGB -> (size, size, 3) with area averaging (aspect ratio not kept)."""
    if pixels.shape[:2] == (size_px, size_px):
        return pixels
    return cast(
        npt.NDArray[np.uint8],
        cv2.resize(pixels, (size_px, size_px), interpolation=cv2.INTER_AREA),
    )


def read_frames(
    path: Path, topics: Mapping[str, str], wanted: Mapping[str, Mapping[int, list[int]]],
    size_px: int, sinks: Mapping[str, npt.NDArray[np.uint8]],
) -> None:  # fmt: skip
    """Decode the camera frames whose header stamps are in ``wanted`` into ``sinks`` rows.

    Args:
        path: the recording.
        topics: camera name -> image topic.
        wanted: camera name -> header stamp -> output rows.
        size_px: output side.
        sinks: camera name -> (N, S, S, 3) output array.
    """
    by_topic = {topic: name for name, topic in topics.items()}
    found = {name: 0 for name in topics}
    with Recording.open(path) as recording:
        for name, topic in topics.items():
            recording.require_topic(topic, (m.IMAGE, m.COMPRESSED_IMAGE), f"camera {name}")
        for raw in recording.iter_raw(list(by_topic)):
            name = by_topic[raw.topic]
            stamp = recording.header_stamp_ns(raw) or raw.log_time_ns
            rows = wanted[name].get(stamp)
            if not rows:
                continue
            message = recording.deserialize(raw)
            try:
                pixels = resize_image(_decode(raw.msgtype, message), size_px)
            except ImageDecodeError as err:
                raise RecordingError(path, f"topic {raw.topic!r}: {err}") from err
            for row in rows:
                sinks[name][row] = pixels
            found[name] += len(rows)
    for name, per_stamp in wanted.items():
        expected = sum(len(r) for r in per_stamp.values())
        if found[name] != expected:
            raise RecordingError(
                path,
                f"camera {name!r} (topic {topics[name]!r}): found {found[name]} of the "
                f"{expected} indexed frames; was the recording changed since ingest?",
            )
