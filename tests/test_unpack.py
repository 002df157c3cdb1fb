"""Unpacking: the reference's worked examples, a bit-by-bit reference on random data, bad lengths."""

from __future__ import annotations

import numpy as np
import pytest

from kinect_driver.unpack import _unpack, unpack10, unpack11

from . import wirekit
from .golden import PACKING


@pytest.mark.parametrize(("bits", "pixels", "packed"), PACKING)
def test_reference_worked_examples(bits, pixels, packed):
    assert _unpack(packed, bits, (1, len(pixels))).ravel().tolist() == pixels
    assert wirekit.pack(np.array(pixels), bits) == packed  # the test's packer agrees with the reference


@pytest.mark.parametrize("seed", range(3))
def test_unpack11_equals_bit_by_bit_reference(seed):
    data = np.random.default_rng(seed).integers(0, 256, 422_400, dtype=np.uint8).tobytes()
    out = unpack11(data)
    assert out.shape == (480, 640) and out.dtype == np.uint16
    assert np.array_equal(out.ravel(), wirekit.unpack_reference(data, 11))
    assert out.max() <= 2047


@pytest.mark.parametrize(("shape", "seed"), [((488, 640), 0), ((480, 640), 1), ((488, 640), 2)])
def test_unpack10_equals_bit_by_bit_reference(shape, seed):
    data = np.random.default_rng(seed).integers(0, 256, shape[0] * shape[1] * 10 // 8, dtype=np.uint8)
    out = unpack10(data, shape)
    assert out.shape == shape
    assert np.array_equal(out.ravel(), wirekit.unpack_reference(data.tobytes(), 10))


def test_round_trip_of_every_value():
    pixels = np.tile(np.arange(2048, dtype=np.uint16), 150)  # 307 200 pixels
    assert np.array_equal(unpack11(wirekit.pack(pixels, 11)).ravel(), pixels)


@pytest.mark.parametrize("length", [0, 1, 422_399, 422_401, 390_400])
def test_wrong_length_is_a_value_error(length):
    with pytest.raises(ValueError, match="422400 packed bytes"):
        unpack11(bytes(length))


def test_wrong_dtype_and_shape_are_refused():
    with pytest.raises(TypeError):
        unpack11(np.zeros(211_200, dtype=np.uint16))
    with pytest.raises(ValueError):
        unpack10(bytes(10), (0, 8))
    with pytest.raises(ValueError):
        unpack10(bytes(5), (1, 3))  # not whole 4-pixel groups
