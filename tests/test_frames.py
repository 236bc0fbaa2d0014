"""Frame conventions: thumbnails and ITU-R 601 luma."""

from __future__ import annotations

import numpy as np
import pytest

from edge.frames import THUMB_SHAPE, to_grey, to_thumbnail

pytestmark = pytest.mark.device


def test_thumbnail_shape_and_dtype():
    img = np.random.default_rng(0).integers(0, 256, (720, 1280, 3), dtype=np.uint8)
    thumb = to_thumbnail(img)
    assert thumb.shape == THUMB_SHAPE and thumb.dtype == np.uint8


def test_grey_is_rounded_601_luma():
    px = np.array([[[255, 0, 0], [0, 255, 0], [0, 0, 255], [10, 20, 30]]], np.uint8)
    grey = to_grey(px)
    np.testing.assert_array_equal(grey[0], [76.0, 150.0, 29.0, 18.0])
    assert grey.dtype == np.float32
