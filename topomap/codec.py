"""JPEG and PNG bytes to and from pixel arrays: the one place that calls OpenCV's image codecs.

Pixels are numpy arrays in a fixed colour order: ``(H, W, 3)`` RGB for colour, ``(H, W)`` for
mono and depth. JPEG and PNG files hold colour as BGR (OpenCV's order), so every function here
converts, and no caller ever sees BGR.
"""

from __future__ import annotations

import struct

import cv2
import numpy as np
import numpy.typing as npt

from topomap.errors import ImageDecodeError

ImageArray = npt.NDArray[np.uint8]
PixelArray = npt.NDArray[np.uint8] | npt.NDArray[np.uint16]

JPEG_QUALITY = 90
"""libjpeg quality (1-100) of the robot's and the simulator's camera images."""
PNG_COMPRESSION = 3
"""zlib level (0-9) of lossless PNGs: raw and re-encoded images in the store."""

_JPEG_SOI = b"\xff\xd8"
_SOF_MARKERS = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
"""JPEG start-of-frame markers (the others in C0..CF are DHT, JPG and DAC)."""
_REDUCED_FLAGS = ((8, cv2.IMREAD_REDUCED_COLOR_8), (4, cv2.IMREAD_REDUCED_COLOR_4),
                  (2, cv2.IMREAD_REDUCED_COLOR_2))  # fmt: skip
"""libjpeg's DCT scalings, largest first: (denominator, imdecode flag)."""


def encode_jpeg(rgb: ImageArray, quality: int = JPEG_QUALITY) -> bytes:
    """JPEG bytes of (H, W, 3) RGB pixels at libjpeg ``quality`` (1-100).

    Raises:
        RuntimeError: OpenCV failed to encode (a bug: valid pixels always encode).
    """
    bgr = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
    ok, buffer = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError(f"OpenCV failed to encode a JPEG of shape {rgb.shape}")
    return bytes(buffer.tobytes())


def encode_png(pixels: PixelArray, compression: int = PNG_COMPRESSION) -> bytes:
    """Lossless PNG bytes of (H, W, 3) RGB or (H, W) mono/depth pixels, uint8 or uint16.

    Args:
        pixels: The image.
        compression: zlib level, 0-9.

    Raises:
        RuntimeError: OpenCV failed to encode (a bug: valid pixels always encode).
    """
    bgr = cv2.cvtColor(pixels, cv2.COLOR_RGB2BGR) if pixels.ndim == 3 else pixels
    ok, buffer = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, compression])
    if not ok:
        raise RuntimeError(f"OpenCV failed to encode a PNG of shape {pixels.shape}")
    return bytes(buffer.tobytes())


def decode_rgb(data: bytes, *, min_width_px: int | None = None) -> ImageArray:
    """(H, W, 3) uint8 RGB of JPEG or PNG bytes; mono becomes three equal channels.

    Args:
        data: The file's bytes.
        min_width_px: When given, a JPEG at least 2, 4 or 8 times this wide is decoded at 1/2,
            1/4 or 1/8 scale by libjpeg itself (the largest that stays this wide), several
            times faster than a full decode; other images come at full size.

    Raises:
        ImageDecodeError: The bytes are not a readable JPEG or PNG.
    """
    flag = cv2.IMREAD_COLOR
    if min_width_px is not None:
        size = _sof_size(data)
        if size is not None:
            for factor, reduced in _REDUCED_FLAGS:
                if size[0] // factor >= min_width_px:
                    flag = reduced
                    break
    bgr = _imdecode(data, flag)
    return np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), dtype=np.uint8)


def decode_pixels(data: bytes) -> PixelArray:
    """Pixels of JPEG or PNG bytes at their own depth, with alpha dropped.

    Returns:
        (H, W, 3) RGB or (H, W) mono/depth, uint8 or uint16 as stored.

    Raises:
        ImageDecodeError: The bytes are not a readable JPEG or PNG, or hold neither 8- nor
            16-bit pixels.
    """
    decoded = _imdecode(data, cv2.IMREAD_UNCHANGED)
    if decoded.dtype not in (np.uint8, np.uint16):
        raise ImageDecodeError(
            f"{len(data)} image bytes hold {decoded.dtype} pixels; supported: uint8, uint16"
        )
    if decoded.ndim == 3:
        code = cv2.COLOR_BGRA2RGB if decoded.shape[2] == 4 else cv2.COLOR_BGR2RGB
        decoded = cv2.cvtColor(decoded, code)
    if decoded.dtype == np.uint16:
        return np.asarray(decoded, dtype=np.uint16)
    return np.asarray(decoded, dtype=np.uint8)


def jpeg_size(data: bytes) -> tuple[int, int]:
    """(width, height) from a JPEG's start-of-frame segment, without decoding.

    Raises:
        ImageDecodeError: No SOI marker or no start-of-frame segment.
    """
    if data[:2] != _JPEG_SOI:
        raise ImageDecodeError(f"{len(data)} bytes do not start with a JPEG SOI marker")
    size = _sof_size(data)
    if size is None:
        raise ImageDecodeError(f"{len(data)} bytes of JPEG have no start-of-frame segment")
    return size


def validate_jpeg(data: bytes) -> tuple[int, int]:
    """Check that a JPEG decodes, at 1/8 scale, and return its full (width, height).

    libjpeg's DCT scaling still entropy-decodes every block, so broken streams are caught,
    but the inverse DCT and colour conversion run on 1/64 of the pixels: about 3x cheaper than
    a full decode. The size comes from the start-of-frame segment.

    Raises:
        ImageDecodeError: The bytes are not a readable JPEG.
    """
    width, height = jpeg_size(data)
    reduced = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_REDUCED_COLOR_8)
    if reduced is None or reduced.shape[:2] != (-(-height // 8), -(-width // 8)):
        raise ImageDecodeError(f"{len(data)} bytes are not a readable jpeg image")
    return width, height


def _imdecode(data: bytes, flag: int) -> cv2.typing.MatLike:
    """``cv2.imdecode`` of the bytes (BGR order), raising instead of returning None.

    Empty bytes, on which OpenCV asserts, are an :class:`ImageDecodeError` too.
    """
    decoded = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), flag) if data else None
    if decoded is None:
        raise ImageDecodeError(f"cannot decode {len(data)} image bytes starting {data[:8]!r}")
    return decoded


def _sof_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) of a JPEG's first start-of-frame segment; None for other bytes."""
    if data[:2] != _JPEG_SOI:
        return None
    pos = 2
    while pos + 4 <= len(data):
        if data[pos] != 0xFF:
            pos += 1
            continue
        marker = data[pos + 1]
        if marker == 0xFF or 0xD0 <= marker <= 0xD9 or marker == 0x01:
            pos += 2 if marker != 0xFF else 1
            continue
        (length,) = struct.unpack_from(">H", data, pos + 2)
        if marker in _SOF_MARKERS and pos + 9 <= len(data):
            height, width = struct.unpack_from(">HH", data, pos + 5)
            return int(width), int(height)
        pos += 2 + length
    return None


__all__ = [
    "JPEG_QUALITY",
    "PNG_COMPRESSION",
    "ImageArray",
    "ImageDecodeError",
    "PixelArray",
    "decode_pixels",
    "decode_rgb",
    "encode_jpeg",
    "encode_png",
    "jpeg_size",
    "validate_jpeg",
]
