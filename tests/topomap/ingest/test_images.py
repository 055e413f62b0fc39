from __future__ import annotations

import struct

import cv2
import numpy as np
import pytest
from image_factories import BLUE, GREEN, RED, quadrants

from topomap.codec import jpeg_size, validate_jpeg
from topomap.ingest.images import (
    CompressedFormat,
    ImageDecodeError,
    decode_compressed_image,
    decode_raw_image,
    load_stored,
    parse_compressed_format,
    store_compressed,
    store_compressed_fast,
    store_raw,
)


def test_rgb8_and_bgr8_give_the_same_rgb_pixels() -> None:
    rgb = quadrants(8, 12)
    from_rgb = decode_raw_image("rgb8", 12, 8, 36, rgb.tobytes())
    from_bgr = decode_raw_image("bgr8", 12, 8, 36, rgb[..., ::-1].copy().tobytes())
    np.testing.assert_array_equal(from_rgb, rgb)
    np.testing.assert_array_equal(from_bgr, rgb)
    assert tuple(from_bgr[0, 0]) == RED


def test_rgba8_drops_alpha() -> None:
    rgba = np.dstack([quadrants(8, 12), np.full((8, 12), 7, np.uint8)])
    np.testing.assert_array_equal(
        decode_raw_image("rgba8", 12, 8, 48, rgba.tobytes()), quadrants(8, 12)
    )


def test_step_zero_is_read_as_packed_rows() -> None:
    rgb = quadrants(8, 12)
    np.testing.assert_array_equal(decode_raw_image("bgr8", 12, 8, 0, rgb.tobytes()), rgb[..., ::-1])


def test_padded_rows_are_cut_to_width() -> None:
    rgb = quadrants(8, 12)
    padded = np.zeros((8, 40), np.uint8)
    padded[:, :36] = rgb.reshape(8, 36)
    np.testing.assert_array_equal(decode_raw_image("rgb8", 12, 8, 40, padded.tobytes()), rgb)


def test_big_endian_flag_is_ignored_for_8_bit_data() -> None:
    mono = np.arange(96, dtype=np.uint8).reshape(8, 12)
    np.testing.assert_array_equal(
        decode_raw_image("mono8", 12, 8, 12, mono.tobytes(), is_bigendian=1), mono
    )


@pytest.mark.parametrize("encoding", ["mono16", "16UC1"])
def test_16_bit_data_honours_byte_order(encoding: str) -> None:
    depth = (np.arange(96, dtype=np.uint16) * 677).reshape(8, 12)
    little = decode_raw_image(encoding, 12, 8, 24, depth.astype("<u2").tobytes())
    big = decode_raw_image(encoding, 12, 8, 24, depth.astype(">u2").tobytes(), is_bigendian=1)
    assert little.dtype == np.uint16
    np.testing.assert_array_equal(little, depth)
    np.testing.assert_array_equal(big, depth)


def mosaic(rgb: np.ndarray, pattern: str) -> np.ndarray:
    """Bayer mosaic (H, W) of an RGB image for a ROS pattern such as 'rggb'."""
    channel = {"r": 0, "g": 1, "b": 2}
    out = np.zeros(rgb.shape[:2], np.uint8)
    for k, (dy, dx) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
        out[dy::2, dx::2] = rgb[dy::2, dx::2, channel[pattern[k]]]
    return out


@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
def test_bayer_patterns_demosaic_to_the_right_colours(pattern: str) -> None:
    rgb = quadrants(16, 16)
    raw = mosaic(rgb, pattern)
    decoded = decode_raw_image(f"bayer_{pattern}8", 16, 16, 16, raw.tobytes())
    assert decoded.shape == (16, 16, 3)
    for (y, x), colour in (((3, 3), RED), ((3, 12), GREEN), ((12, 3), BLUE)):
        np.testing.assert_allclose(decoded[y, x], colour, atol=2)


def yuv_of(rgb: tuple[int, int, int]) -> tuple[int, int, int]:
    """BT.601 limited-range Y, U, V (what OpenCV's YUV422 conversions expect)."""
    r, g, b = rgb
    y = 16 + 0.257 * r + 0.504 * g + 0.098 * b
    u = 128 - 0.148 * r - 0.291 * g + 0.439 * b
    v = 128 + 0.439 * r - 0.368 * g - 0.071 * b
    return round(y), round(u), round(v)


@pytest.mark.parametrize(("encoding", "order"), [("yuv422", "uyvy"), ("yuv422_yuy2", "yuyv")])
def test_packed_yuv422_decodes_to_rgb(encoding: str, order: str) -> None:
    y, u, v = yuv_of(RED)
    pair = {"uyvy": [u, y, v, y], "yuyv": [y, u, y, v]}[order]
    data = np.tile(np.array(pair, np.uint8), 4 * 8)  # 8 x 8 pixels
    decoded = decode_raw_image(encoding, 8, 8, 16, data.tobytes())
    assert decoded.shape == (8, 8, 3)
    np.testing.assert_allclose(decoded[4, 4], RED, atol=4)


def test_unknown_raw_encoding_lists_supported_ones() -> None:
    with pytest.raises(
        ImageDecodeError, match=r"encoding '32FC1' is not supported; supported: .*rgb8"
    ):
        decode_raw_image("32FC1", 4, 4, 16, bytes(64))


def test_short_data_names_the_sizes() -> None:
    with pytest.raises(
        ImageDecodeError, match=r"data has 10 bytes, 'rgb8' 4x4 with step=12 needs 48"
    ):
        decode_raw_image("rgb8", 4, 4, 12, bytes(10))


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("jpeg", CompressedFormat("jpeg", "", "")),
        ("PNG", CompressedFormat("png", "", "")),
        ("rgb8; jpeg compressed bgr8", CompressedFormat("jpeg", "rgb8", "bgr8")),
        ("mono8; jpeg compressed ", CompressedFormat("jpeg", "mono8", "")),
        ("16UC1; png compressed ", CompressedFormat("png", "16uc1", "")),
        ("bgr8; jpeg compressed rgb8", CompressedFormat("jpeg", "bgr8", "rgb8")),
        ("16UC1; compressedDepth", CompressedFormat("png", "16uc1", "", is_compressed_depth=True)),
        (
            "32FC1; compressedDepth png",
            CompressedFormat("png", "32fc1", "", is_compressed_depth=True),
        ),
    ],
)
def test_format_strings_parse(text: str, expected: CompressedFormat) -> None:
    assert parse_compressed_format(text) == expected


def test_unknown_compressed_format_is_an_error() -> None:
    with pytest.raises(ImageDecodeError, match=r"compressed format 'webp' is not supported"):
        parse_compressed_format("webp")


def jpeg_of(bgr: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 98])
    assert ok
    return data.tobytes()


def test_standard_jpeg_is_kept_byte_for_byte_and_decodes_to_rgb() -> None:
    rgb = quadrants(32, 32)
    data = jpeg_of(rgb[..., ::-1].copy())
    stored, pixels = store_compressed(parse_compressed_format("rgb8; jpeg compressed bgr8"), data)
    assert stored.data == data and stored.encoding == "jpeg"
    assert (stored.width, stored.height) == (32, 32)
    np.testing.assert_allclose(pixels[4, 4], RED, atol=6)


def test_swapped_channel_jpeg_is_reencoded_to_png_with_true_colours() -> None:
    rgb = quadrants(32, 32)
    data = jpeg_of(rgb)  # RGB bytes handed to an encoder that expects BGR
    stored, pixels = store_compressed(parse_compressed_format("bgr8; jpeg compressed rgb8"), data)
    np.testing.assert_allclose(pixels[4, 4], RED, atol=6)
    assert stored.encoding == "png"
    np.testing.assert_array_equal(load_stored(stored), pixels)


def test_compressed_depth_header_is_skipped() -> None:
    depth = (np.arange(64, dtype=np.uint16) * 1000).reshape(8, 8)
    ok, png = cv2.imencode(".png", depth)
    assert ok
    data = struct.pack("<iff", 0, 0.0, 0.0) + png.tobytes()
    decoded = decode_compressed_image(parse_compressed_format("16UC1; compressedDepth"), data)
    np.testing.assert_array_equal(decoded, depth)


def test_corrupt_jpeg_is_an_error() -> None:
    with pytest.raises(ImageDecodeError, match=r"100 bytes are not a readable jpeg image"):
        decode_compressed_image(parse_compressed_format("jpeg"), bytes(100))


def test_raw_images_are_stored_as_lossless_png() -> None:
    rgb = quadrants(8, 12)
    stored, pixels = store_raw("bgr8", 12, 8, 36, rgb[..., ::-1].copy().tobytes())
    assert stored.encoding == "png" and (stored.width, stored.height) == (12, 8)
    np.testing.assert_array_equal(load_stored(stored), rgb)
    np.testing.assert_array_equal(pixels, rgb)


@pytest.mark.parametrize(
    ("width", "height", "progressive"), [(61, 37, 0), (640, 480, 0), (33, 100, 1)]
)
def test_jpeg_size_and_reduced_validation_match_a_full_decode(
    width: int, height: int, progressive: int
) -> None:
    rng = np.random.default_rng(width)
    image = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_PROGRESSIVE, progressive])
    assert ok
    data = encoded.tobytes()
    assert jpeg_size(data) == (width, height)
    assert validate_jpeg(data) == (width, height)
    fast = store_compressed_fast(parse_compressed_format("jpeg"), data)
    full, pixels = store_compressed(parse_compressed_format("jpeg"), data)
    assert fast == full and pixels.shape == (height, width, 3)
