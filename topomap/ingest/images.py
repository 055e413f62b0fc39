"""Decoding of sensor_msgs/Image and sensor_msgs/CompressedImage payloads, and their storage form.

Decoded images are numpy arrays in a fixed colour order: ``(H, W, 3)`` RGB for colour,
``(H, W)`` for mono and depth (uint8 or uint16). Stored images are compressed bytes:

* CompressedImage JPEG/PNG bytes are kept exactly as recorded when their colour order is the
  standard one (what a JPEG/PNG holds as BGR are true colours), so nothing is re-encoded;
* raw Images, and compressed images whose payload has swapped channels (e.g. format
  ``'bgr8; jpeg compressed rgb8'``), are encoded to PNG, which is lossless and keeps 16-bit
  depth.

The JPEG/PNG codec itself is :mod:`topomap.codec`; this module adds what ROS messages mean.
"""

from __future__ import annotations

import logging
import struct
from dataclasses import dataclass
from typing import Protocol, cast

import cv2
import numpy as np
import numpy.typing as npt

from topomap.codec import PixelArray, decode_pixels, encode_png, validate_jpeg
from topomap.errors import ImageDecodeError

logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class RawLayout:
    """How one sensor_msgs/Image encoding lays out its pixels."""

    channels: int
    dtype: type[np.uint8] | type[np.uint16]
    conversion: int | None
    """cv2 colour conversion to RGB (or None when the pixels are already RGB or mono)."""
    is_packed_yuv: bool = False


_RAW_LAYOUTS: dict[str, RawLayout] = {
    "rgb8": RawLayout(3, np.uint8, None),
    "bgr8": RawLayout(3, np.uint8, cv2.COLOR_BGR2RGB),
    "rgba8": RawLayout(4, np.uint8, cv2.COLOR_RGBA2RGB),
    "bgra8": RawLayout(4, np.uint8, cv2.COLOR_BGRA2RGB),
    "8uc3": RawLayout(3, np.uint8, cv2.COLOR_BGR2RGB),
    "mono8": RawLayout(1, np.uint8, None),
    "8uc1": RawLayout(1, np.uint8, None),
    "mono16": RawLayout(1, np.uint16, None),
    "16uc1": RawLayout(1, np.uint16, None),
    # ROS names the mosaic by its first 2x2 block; OpenCV by the second row's pair (cv_bridge).
    "bayer_rggb8": RawLayout(1, np.uint8, cv2.COLOR_BayerBG2RGB),
    "bayer_bggr8": RawLayout(1, np.uint8, cv2.COLOR_BayerRG2RGB),
    "bayer_gbrg8": RawLayout(1, np.uint8, cv2.COLOR_BayerGR2RGB),
    "bayer_grbg8": RawLayout(1, np.uint8, cv2.COLOR_BayerGB2RGB),
    "yuv422": RawLayout(2, np.uint8, cv2.COLOR_YUV2RGB_UYVY, is_packed_yuv=True),
    "uyvy": RawLayout(2, np.uint8, cv2.COLOR_YUV2RGB_UYVY, is_packed_yuv=True),
    "yuv422_yuy2": RawLayout(2, np.uint8, cv2.COLOR_YUV2RGB_YUY2, is_packed_yuv=True),
    "yuyv": RawLayout(2, np.uint8, cv2.COLOR_YUV2RGB_YUY2, is_packed_yuv=True),
}

RAW_ENCODINGS: tuple[str, ...] = tuple(sorted(_RAW_LAYOUTS))
"""sensor_msgs/Image encodings that :func:`decode_raw_image` reads (case-insensitive)."""


def decode_raw_image(
    encoding: str, width: int, height: int, step: int, data: bytes, *, is_bigendian: int = 0
) -> PixelArray:
    """Pixels of a sensor_msgs/Image.

    ``step == 0`` (a producer bug seen in real bags) is read as a tightly packed row, and
    ``is_bigendian`` is ignored for 8-bit data, where byte order cannot matter.

    Args:
        encoding: The message's ``encoding`` field, e.g. ``'bgr8'``.
        width: Columns.
        height: Rows.
        step: Bytes per row, or 0.
        is_bigendian: The message's byte-order flag.
        data: The pixel bytes.

    Returns:
        (H, W, 3) uint8 RGB for colour encodings, (H, W) uint8 or uint16 for mono and depth.

    Raises:
        ImageDecodeError: The encoding is unknown or the data does not fit the size.
    """
    layout = _RAW_LAYOUTS.get(encoding.strip().lower())
    if layout is None:
        raise ImageDecodeError(
            f"encoding {encoding!r} is not supported; supported: {', '.join(RAW_ENCODINGS)}"
        )
    if width <= 0 or height <= 0:
        raise ImageDecodeError(f"image size {width}x{height} is invalid")
    itemsize = np.dtype(layout.dtype).itemsize
    row_bytes = width * layout.channels * itemsize
    if step == 0:
        step = row_bytes
    if step < row_bytes:
        raise ImageDecodeError(
            f"step={step} is below width*bytes_per_pixel={row_bytes} for encoding {encoding!r}"
        )
    if len(data) < step * (height - 1) + row_bytes:
        raise ImageDecodeError(
            f"data has {len(data)} bytes, {encoding!r} {width}x{height} with step={step} needs "
            f"{step * height}"
        )
    rows = np.frombuffer(data, dtype=np.uint8, count=step * (height - 1) + row_bytes)
    rows = np.lib.stride_tricks.as_strided(rows, shape=(height, row_bytes), strides=(step, 1))
    packed = np.ascontiguousarray(rows)
    if itemsize == 2:
        order = ">" if is_bigendian else "<"
        pixels16 = packed.view(np.dtype(f"{order}u2")).astype(np.uint16)
        return pixels16.reshape(height, width)
    shape = (height, width) if layout.channels == 1 else (height, width, layout.channels)
    image = packed.reshape(shape)
    if layout.conversion is not None:
        return np.asarray(cv2.cvtColor(image, layout.conversion), dtype=np.uint8)
    return image


@dataclass(frozen=True, slots=True)
class CompressedFormat:
    """A parsed sensor_msgs/CompressedImage ``format`` string."""

    codec: str
    """'jpeg' or 'png'."""
    source_encoding: str
    """Encoding of the image before compression ('' when the format does not say)."""
    payload_encoding: str
    """Channel order handed to the encoder ('' for the standard order)."""
    is_compressed_depth: bool = False
    """compressed_depth_image_transport's layout: a 12-byte header, then PNG."""

    @property
    def is_swapped(self) -> bool:
        """Whether the payload holds RGB where a standard JPEG/PNG holds BGR."""
        return self.payload_encoding in ("rgb8", "rgba8", "rgb16", "rgba16")


_CODECS = {"jpeg": "jpeg", "jpg": "jpeg", "png": "png"}


def parse_compressed_format(text: str) -> CompressedFormat:
    """Parse a CompressedImage format string.

    Accepts ``'jpeg'``, ``'png'``, ``'rgb8; jpeg compressed bgr8'``, ``'mono8; jpeg compressed '``
    and ``'16UC1; compressedDepth'``.

    Raises:
        ImageDecodeError: Neither JPEG, PNG nor compressedDepth is named.
    """
    raw = text.strip()
    lowered = raw.lower()
    if ";" in lowered:
        source, rest = (part.strip() for part in lowered.split(";", 1))
    else:
        source, rest = "", lowered
    if rest.startswith("compresseddepth"):
        return CompressedFormat("png", source, "", is_compressed_depth=True)
    words = rest.split()
    codec = _CODECS.get(words[0]) if words else None
    if codec is None:
        raise ImageDecodeError(
            f"compressed format {text!r} is not supported; expected jpeg, png or "
            "compressedDepth, optionally as '<encoding>; <jpeg|png> compressed <encoding>'"
        )
    payload = words[2] if len(words) >= 3 and words[1] == "compressed" else ""
    return CompressedFormat(codec, source, payload)


_COMPRESSED_DEPTH_HEADER = struct.Struct("<iff")


def decode_compressed_image(fmt: CompressedFormat, data: bytes) -> PixelArray:
    """Pixels of a sensor_msgs/CompressedImage payload.

    Args:
        fmt: Its parsed ``format`` string.
        data: The compressed bytes.

    Returns:
        (H, W, 3) uint8 RGB for colour, (H, W) uint8 or uint16 for mono and depth
        (compressedDepth 32FC1 inverse depth is returned as uint16 millimetres).

    Raises:
        ImageDecodeError: The bytes are not a readable JPEG/PNG.
    """
    payload = data
    depth_params: tuple[float, float] | None = None
    if fmt.is_compressed_depth:
        if len(data) <= _COMPRESSED_DEPTH_HEADER.size:
            raise ImageDecodeError(f"compressedDepth payload of {len(data)} bytes has no image")
        _, quant_a, quant_b = _COMPRESSED_DEPTH_HEADER.unpack_from(data)
        payload = data[_COMPRESSED_DEPTH_HEADER.size :]
        if fmt.source_encoding == "32fc1":
            depth_params = (quant_a, quant_b)
    try:
        decoded = decode_pixels(payload)
    except ImageDecodeError as err:
        message = f"{len(payload)} bytes are not a readable {fmt.codec} image"
        raise ImageDecodeError(message) from err
    if depth_params is not None:
        quant_a, quant_b = depth_params
        inverse = decoded.astype(np.float64)
        with np.errstate(divide="ignore"):
            depth_m = np.where(inverse > 0, quant_a / (inverse - quant_b), 0.0)
        return np.clip(depth_m * 1000.0, 0, 65535).astype(np.uint16)
    if decoded.ndim == 3 and fmt.is_swapped:
        # The file's BGR slots hold R, G, B: undo the codec's BGR -> RGB swap.
        decoded = decoded[..., ::-1].copy()
    return decoded


@dataclass(frozen=True, slots=True)
class StoredImage:
    """An image in the store's form: compressed bytes plus their size."""

    data: bytes
    encoding: str
    """'jpeg' or 'png'."""
    width: int
    height: int


def store_compressed(fmt: CompressedFormat, data: bytes) -> tuple[StoredImage, PixelArray]:
    """The stored form of a CompressedImage, and its decoded pixels (which validate it).

    Bytes in the standard colour order are kept as recorded; others are re-encoded to PNG.
    """
    pixels = decode_compressed_image(fmt, data)
    height, width = pixels.shape[:2]
    if fmt.is_compressed_depth or fmt.is_swapped:
        return StoredImage(encode_png(pixels), "png", width, height), pixels
    return StoredImage(data, fmt.codec, width, height), pixels


def store_compressed_fast(fmt: CompressedFormat, data: bytes) -> StoredImage:
    """The stored form of a CompressedImage, validating standard JPEGs by :func:`validate_jpeg`.

    Other images (PNG, swapped channels, compressed depth) go through :func:`store_compressed`.
    """
    if fmt.codec == "jpeg" and not (fmt.is_swapped or fmt.is_compressed_depth):
        width, height = validate_jpeg(data)
        return StoredImage(data, "jpeg", width, height)
    stored, _ = store_compressed(fmt, data)
    return stored


def store_raw(
    encoding: str, width: int, height: int, step: int, data: bytes, *, is_bigendian: int = 0
) -> tuple[StoredImage, PixelArray]:
    """The stored (PNG) form of a raw sensor_msgs/Image, and its decoded pixels."""
    pixels = decode_raw_image(encoding, width, height, step, data, is_bigendian=is_bigendian)
    return StoredImage(encode_png(pixels), "png", width, height), pixels


def load_stored(image: StoredImage) -> PixelArray:
    """Pixels of a stored image: (H, W, 3) RGB or (H, W) mono/depth."""
    return decode_compressed_image(CompressedFormat(image.encoding, "", ""), image.data)


class _ImageMessage(Protocol):
    encoding: str
    width: int
    height: int
    step: int
    is_bigendian: int
    data: npt.NDArray[np.uint8]


class _CompressedMessage(Protocol):
    format: str
    data: npt.NDArray[np.uint8]


IMAGE_MSGTYPE = "sensor_msgs/msg/Image"


def decode_image_message(msgtype: str, message: object) -> PixelArray:
    """Pixels of a deserialised sensor_msgs/Image or CompressedImage (see the module doc).

    Raises:
        ImageDecodeError: The encoding is unknown or the bytes are not a readable image.
    """
    if msgtype == IMAGE_MSGTYPE:
        image = cast(_ImageMessage, message)
        return decode_raw_image(
            image.encoding, image.width, image.height, image.step, image.data.tobytes(),
            is_bigendian=image.is_bigendian,
        )  # fmt: skip
    compressed = cast(_CompressedMessage, message)
    fmt = parse_compressed_format(compressed.format)
    return decode_compressed_image(fmt, compressed.data.tobytes())


def store_image_message(
    msgtype: str, message: object, *, is_full_decode: bool = False
) -> StoredImage:
    """The stored form of a deserialised Image or CompressedImage (decoded to validate it).

    Standard JPEGs are validated at 1/8 scale (:func:`validate_jpeg`) unless
    ``is_full_decode``; everything else is decoded in full.

    Raises:
        ImageDecodeError: The encoding is unknown or the bytes are not a readable image.
    """
    if msgtype == IMAGE_MSGTYPE:
        image = cast(_ImageMessage, message)
        stored, _ = store_raw(
            image.encoding, image.width, image.height, image.step, image.data.tobytes(),
            is_bigendian=image.is_bigendian,
        )  # fmt: skip
        return stored
    compressed = cast(_CompressedMessage, message)
    fmt = parse_compressed_format(compressed.format)
    if is_full_decode:
        stored, _ = store_compressed(fmt, compressed.data.tobytes())
        return stored
    return store_compressed_fast(fmt, compressed.data.tobytes())


__all__ = [
    "IMAGE_MSGTYPE",
    "RAW_ENCODINGS",
    "CompressedFormat",
    "ImageDecodeError",
    "RawLayout",
    "StoredImage",
    "decode_compressed_image",
    "decode_image_message",
    "decode_raw_image",
    "load_stored",
    "parse_compressed_format",
    "store_compressed",
    "store_compressed_fast",
    "store_image_message",
    "store_raw",
]
