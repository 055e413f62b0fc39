from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from image_factories import BLUE, GREEN, RED, quadrants

from topomap.codec import (
    decode_pixels,
    decode_rgb,
    encode_jpeg,
    encode_png,
    jpeg_size,
    validate_jpeg,
)
from topomap.errors import ImageDecodeError, TopomapError


def test_jpeg_round_trip_keeps_rgb_order() -> None:
    rgb = quadrants(32, 48)
    decoded = decode_rgb(encode_jpeg(rgb, 95))
    assert decoded.shape == rgb.shape and decoded.dtype == np.uint8
    for (row, col), colour in zip([(4, 4), (4, 40), (28, 4)], [RED, GREEN, BLUE], strict=True):
        np.testing.assert_allclose(decoded[row, col], colour, atol=8)


def test_jpeg_bytes_are_opencvs_of_the_bgr_pixels() -> None:
    rgb = np.random.default_rng(3).integers(0, 256, (40, 56, 3), dtype=np.uint8)
    ok, reference = cv2.imencode(".jpg", rgb[..., ::-1].copy(), [cv2.IMWRITE_JPEG_QUALITY, 77])
    assert ok
    assert encode_jpeg(rgb, 77) == reference.tobytes()


def test_jpeg_quality_changes_the_bytes() -> None:
    rgb = np.random.default_rng(4).integers(0, 256, (40, 56, 3), dtype=np.uint8)
    assert len(encode_jpeg(rgb, 30)) < len(encode_jpeg(rgb, 95))


def test_jpeg_of_a_flipped_view_equals_jpeg_of_its_copy() -> None:
    rgb = quadrants(32, 48)
    flipped = rgb[::-1, ::-1]  # negative strides, as a renderer's flipped buffer
    assert encode_jpeg(flipped, 90) == encode_jpeg(flipped.copy(), 90)


@settings(max_examples=25, deadline=None)
@given(
    height=st.integers(1, 24),
    width=st.integers(1, 24),
    channels=st.sampled_from([1, 3]),
    is_16bit=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_png_round_trip_is_lossless(
    height: int, width: int, channels: int, is_16bit: bool, seed: int
) -> None:
    dtype = np.uint16 if is_16bit else np.uint8
    shape = (height, width) if channels == 1 else (height, width, 3)
    pixels = np.random.default_rng(seed).integers(0, np.iinfo(dtype).max, shape, dtype=dtype)
    decoded = decode_pixels(encode_png(pixels))
    assert decoded.dtype == dtype
    np.testing.assert_array_equal(decoded, pixels)


def test_png_compression_level_keeps_the_pixels() -> None:
    rgb = quadrants(32, 48)
    fast, small = encode_png(rgb, compression=0), encode_png(rgb, compression=9)
    assert len(small) < len(fast)
    np.testing.assert_array_equal(decode_pixels(fast), decode_pixels(small))


def test_decode_rgb_spreads_mono_over_three_channels() -> None:
    mono = np.arange(48, dtype=np.uint8).reshape(6, 8)
    rgb = decode_rgb(encode_png(mono))
    assert rgb.shape == (6, 8, 3)
    for channel in range(3):
        np.testing.assert_array_equal(rgb[..., channel], mono)


def test_decode_pixels_drops_alpha() -> None:
    rgb = quadrants(8, 12)
    bgra = np.dstack([rgb[..., ::-1], np.full((8, 12), 9, np.uint8)])
    ok, png = cv2.imencode(".png", bgra)
    assert ok
    np.testing.assert_array_equal(decode_pixels(png.tobytes()), rgb)


def test_decode_rgb_reduces_a_large_jpeg_to_the_asked_width() -> None:
    rgb = np.zeros((480, 1600, 3), np.uint8)
    rgb[:, :800] = RED
    data = encode_jpeg(rgb, 90)
    assert decode_rgb(data).shape == (480, 1600, 3)
    assert decode_rgb(data, min_width_px=400).shape == (120, 400, 3)  # 1/4
    assert decode_rgb(data, min_width_px=300).shape == (120, 400, 3)  # 1/8 would be 200 wide
    assert decode_rgb(data, min_width_px=100).shape == (60, 200, 3)  # 1/8
    assert decode_rgb(data, min_width_px=1000).shape == (480, 1600, 3)
    reduced = decode_rgb(data, min_width_px=100)
    np.testing.assert_allclose(reduced[30, 20], RED, atol=8)


def test_decode_rgb_of_a_png_ignores_the_width() -> None:
    rgb = quadrants(64, 96)
    np.testing.assert_array_equal(decode_rgb(encode_png(rgb), min_width_px=8), rgb)


def test_jpeg_size_reads_the_frame_header() -> None:
    rgb = np.random.default_rng(5).integers(0, 256, (37, 61, 3), dtype=np.uint8)
    ok, progressive = cv2.imencode(".jpg", rgb, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])
    assert ok
    assert jpeg_size(encode_jpeg(rgb, 90)) == (61, 37)
    assert jpeg_size(progressive.tobytes()) == (61, 37)
    assert validate_jpeg(progressive.tobytes()) == (61, 37)


def test_jpeg_size_names_what_is_missing() -> None:
    with pytest.raises(ImageDecodeError, match=r"5 bytes do not start with a JPEG SOI marker"):
        jpeg_size(b"\x89PNG\r")
    with pytest.raises(ImageDecodeError, match=r"6 bytes of JPEG have no start-of-frame segment"):
        jpeg_size(b"\xff\xd8\xff\xd9\x00\x00")


def test_reduced_validation_catches_broken_jpegs() -> None:
    ok, encoded = cv2.imencode(".jpg", np.full((64, 64, 3), 90, np.uint8))
    assert ok
    data = encoded.tobytes()
    with pytest.raises(ImageDecodeError, match=r"not a readable jpeg"):
        validate_jpeg(data[: len(data) // 2])
    with pytest.raises(ImageDecodeError, match=r"do not start with a JPEG SOI marker"):
        validate_jpeg(b"\x89PNG" + data)


@pytest.mark.parametrize("decode", [decode_rgb, decode_pixels])
def test_corrupt_bytes_are_an_error_naming_them(decode: Callable[[bytes], np.ndarray]) -> None:
    with pytest.raises(ImageDecodeError, match=r"cannot decode 4 image bytes starting b'nope'"):
        decode(b"nope")
    png = encode_png(quadrants(32, 48))
    broken = png[:8] + bytes(len(png) - 8)  # PNG signature, zeroed chunks
    with pytest.raises(ImageDecodeError, match=rf"cannot decode {len(png)} image bytes starting"):
        decode(broken)


def test_decode_error_is_an_input_error() -> None:
    with pytest.raises(TopomapError, match=r"cannot decode 0 image bytes"):
        decode_rgb(b"")
