"""Each descriptor module declares its facts; ``edge.descriptors`` resolves names from them."""

from __future__ import annotations

import subprocess
import sys

import pytest

from edge.descriptors import (
    METHOD_NAMES,
    canonical_method,
    get_method,
    method_aliases,
    temporal_pad_for,
)
from edge.errors import ConfigError


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_module_declares_its_facts(name):
    module = get_method(name)
    assert module.NAME == name
    assert isinstance(module.ALIASES, tuple)
    assert isinstance(module.DIM, int) and module.DIM > 0
    assert isinstance(module.WINDOW, int) and module.WINDOW >= 1
    assert module.TEMPORAL_PAD in ("symmetric", "replicate")


def test_names_and_aliases_resolve():
    assert method_aliases() == {"sift": "dsift", "dense_sift": "dsift"}
    for name in METHOD_NAMES:
        assert canonical_method(name.upper().replace("_", "-")) == name
    assert canonical_method("Dense-SIFT") == "dsift"
    with pytest.raises(ConfigError, match="unknown descriptor method 'surf'"):
        canonical_method("surf")


def test_temporal_padding_per_method():
    pads = {name: temporal_pad_for(name) for name in METHOD_NAMES}
    assert pads == {"sf_gabor": "replicate", "dsift": "replicate", "st_gabor": "symmetric",
                    "st_gauss": "symmetric", "hog3d": "replicate", "lw_color": "replicate"}
    assert temporal_pad_for("st_gabor", "replicate") == "replicate"
    with pytest.raises(ConfigError, match="unknown temporal padding 'wrap'"):
        temporal_pad_for("hog3d", "wrap")


def test_importing_the_package_is_cheap():
    code = ("import sys, edge.descriptors as d; d.canonical_method('sf_gabor'); "
            "print(','.join(m for m in ('numpy', 'cv2', 'onnx', 'edge.descriptors.sf_gabor') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
    code = "import sys, edge.descriptors as d; d.canonical_method('sift'); print('onnx' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
