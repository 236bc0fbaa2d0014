"""Frame sources of edge localize: image folders, video files, errors."""

from __future__ import annotations

import numpy as np
import pytest

from edge.errors import ConfigError, EdgeError
from edge.localize.sources import open_source

pytestmark = pytest.mark.device


def images(n=6, shape=(240, 320, 3)):
    rng = np.random.default_rng(0)
    return [rng.integers(0, 256, shape, dtype=np.uint8) for _ in range(n)]


def test_image_folder(tmp_path):
    import cv2

    for i, im in enumerate(images()):
        cv2.imwrite(str(tmp_path / f"{i:05d}.png"), im)
    frames = list(open_source(str(tmp_path), fps=5.0))
    assert len(frames) == 6
    t = np.array([f[0] for f in frames])
    np.testing.assert_allclose(np.diff(t), 0.2, atol=1e-6)
    assert all(f[1].shape == (117, 208, 3) and f[1].dtype == np.uint8 for f in frames)


def test_video_file(tmp_path):
    import cv2

    path = tmp_path / "walk.avi"
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (320, 240))
    for im in images(8):
        out.write(im)
    out.release()
    frames = list(open_source(str(path)))
    assert len(frames) == 8
    assert np.all(np.diff([f[0] for f in frames]) > 0)


def test_bad_sources_name_themselves(tmp_path):
    with pytest.raises(ConfigError, match="nowhere.mp4"):
        open_source(str(tmp_path / "nowhere.mp4"))
    with pytest.raises(ConfigError, match="--fps"):
        open_source(str(tmp_path), fps=0)
    with pytest.raises(EdgeError, match="video9"):
        next(iter(open_source("/dev/video9")))
    with pytest.raises(ConfigError, match="C0"):
        next(iter(open_source("synthetic:C0")))
