"""The wearable's default method: one constant, a method with a fast path, used by the demos."""

from __future__ import annotations

import inspect
import sys
from pathlib import Path

TOOLS = Path(__file__).resolve().parent.parent / "tools"


def test_the_default_method_is_a_method_with_a_fast_path():
    from edge.descriptors import METHOD_NAMES, WEARABLE_METHOD, canonical_method
    from edge.evaluate.config import PATCH_METHODS

    assert canonical_method(WEARABLE_METHOD) == WEARABLE_METHOD in METHOD_NAMES
    assert WEARABLE_METHOD in PATCH_METHODS, "the wearable runs HA word cells and chi2"


def test_the_demos_build_with_the_default_method(monkeypatch):
    from edge.descriptors import WEARABLE_METHOD

    monkeypatch.syspath_prepend(str(TOOLS))
    sys.modules.pop("demo_models", None)
    import demo_models

    sig = inspect.signature(demo_models.current_vocabulary)
    assert sig.parameters["method"].default == WEARABLE_METHOD
    assert inspect.signature(demo_models.current_model).parameters["method"].default is None
    for tool in ("replay_demo.py", "grow_demo.py"):
        text = (TOOLS / tool).read_text()
        assert "WEARABLE_METHOD" in text and '"sf_gabor"' not in text, tool
