"""Reference descriptors in NumPy/OpenCV, written to read like the paper.

Each method is one module ``edge/descriptors/<name>.py`` declaring its facts
as module constants:

- ``NAME``: the method's name (the module's own, one of :data:`METHOD_NAMES`);
- ``ALIASES``: other names it answers to (``sift`` for ``dsift``), a tuple;
- ``DIM``: descriptor dimension;
- ``WINDOW``: frames the descriptor needs (1 for purely spatial methods); the
  encoded frame is the centre one, ``WINDOW // 2``;
- ``TEMPORAL_PAD``: how a window is filled at a pass's first and last frames,
  ``"symmetric"`` or ``"replicate"`` (:mod:`edge.descriptors.temporal`);
- the dense grid's defaults where it has one (``BORDER`` and ``STRIDE``, or
  ``STEP``);

and defining

- ``describe(frames, **params) -> (N, DIM) float32``, ``frames`` being
  ``(WINDOW, 117, 208, 3) uint8`` RGB; rows are L2-normalised;
- ``grid_points(height=117, width=208, **params) -> (N, 2)`` the (row, col)
  centres of the dense grid (``(1, 2)`` of the frame centre for whole-frame methods).

This package is the one place that resolves a name to a method, from those
constants: :func:`canonical_method` (a name or alias to its ``NAME``),
:func:`get_method` (the module), :func:`temporal_pad_for` (its padding rule)
and :func:`method_aliases`; :data:`METHOD_NAMES` lists the methods and
:data:`WEARABLE_METHOD` names the wearable's default one.
:func:`check_params` validates parameters given by a user (``--param KEY=VALUE``)
against the method's ``describe`` before anything is computed.  Importing the
package loads no descriptor module (nor NumPy); an alias or a padding rule
loads them when first asked for.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import math
from types import ModuleType

METHOD_NAMES = ("sf_gabor", "dsift", "st_gabor", "st_gauss", "hog3d", "lw_color")

#: The wearable's default descriptor method: what the demos (``make replay``, ``make grow``)
#: build their vocabulary and models with, and the method a site's model is built with
#: unless it says otherwise.  Chosen on evidence: docs/REALTIME.md, "The wearable's default
#: method" (accuracy of every method's fast path against its cost a frame).
WEARABLE_METHOD = "sf_gabor"


def method_aliases() -> dict[str, str]:
    """``{alias: method}`` from the ``ALIASES`` of every method module."""
    return dict(_method_aliases())


@functools.cache
def _method_aliases() -> dict[str, str]:
    return {alias: method for method in METHOD_NAMES
            for alias in importlib.import_module(f"edge.descriptors.{method}").ALIASES}


def canonical_method(name: str) -> str:
    """``name`` (any case, ``-`` for ``_``, or an alias) as in :data:`METHOD_NAMES`.

    Raises ConfigError naming the methods when ``name`` is none of them.
    """
    key = str(name).lower().replace("-", "_")
    if key not in METHOD_NAMES:
        key = _method_aliases().get(key, key)
    if key not in METHOD_NAMES:
        from edge.errors import ConfigError

        raise ConfigError(
            f"unknown descriptor method {name!r}; choose one of {', '.join(METHOD_NAMES)}"
        )
    return key


def get_method(name: str) -> ModuleType:
    """The descriptor module for ``name`` (one of :data:`METHOD_NAMES`, or an alias)."""
    return importlib.import_module(f"edge.descriptors.{canonical_method(name)}")


def temporal_pad_for(method: str, override: str | None = None) -> str:
    """How ``method``'s window is filled at a pass's ends: its module's ``TEMPORAL_PAD``.

    ``override`` (``"replicate"`` or ``"symmetric"``) replaces it when given.
    """
    if override is None:
        return get_method(method).TEMPORAL_PAD
    from edge.descriptors.temporal import PAD_MODES
    from edge.errors import ConfigError

    if override not in PAD_MODES:
        raise ConfigError(f"unknown temporal padding {override!r}; choose one of "
                          f"{', '.join(sorted(PAD_MODES))}")
    return override


#: Other names accepted for a parameter: the grid's spacing is ``stride`` in the
#: lobe methods and ``step`` in dense SIFT and HOG3D; either name works for all.
PARAM_ALIASES = {"step": "stride", "stride": "step"}

#: Least values of the numeric parameters (``None``: any finite number).
_MINIMUM = {"step": 1, "stride": 1, "bin_size": 1, "subblock_size": 1, "border": 0,
            "smooth": 0.0, "window_size": 1e-6, "clip": 1e-6, "eps": 1e-12, "min_mass": 0.0}
#: Allowed values of the text parameters.
_CHOICES = {"lobe_form": ("reference", "paper"), "undefined_azimuth": ("zero", "bin0")}


def _parameters(name: str) -> list[inspect.Parameter]:
    sig = inspect.signature(get_method(name).describe)
    return [p for p in sig.parameters.values()
            if p.name != "frames" and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]


def method_params(name: str) -> dict:
    """``{parameter: default}`` of the method's ``describe`` (everything but ``frames``)."""
    return {p.name: p.default for p in _parameters(name)}


def _describe_value(value) -> str:
    return "null" if value is None else repr(value)


def check_params(name: str, params: dict | None) -> dict:
    """``params`` for method ``name`` with aliases resolved; ConfigError naming a bad one.

    Each name must be a parameter of the method's ``describe`` (the message
    lists them with their defaults); each value must have the default's
    type (an integer, a number, true/false, one of the allowed words) and a
    sensible range; and the frame must still hold at least one descriptor.
    """
    from edge.errors import ConfigError

    module = get_method(name)
    method = module.__name__.rsplit(".", 1)[-1]
    known = method_params(name)
    nullable = {p.name for p in _parameters(name) if p.default is None or "None" in str(p.annotation)}
    listing = ", ".join(f"{k}={_describe_value(v)}" for k, v in known.items()) or "none"
    out = {}
    for key, value in dict(params or {}).items():
        given = key
        if key not in known and PARAM_ALIASES.get(key) in known:
            key = PARAM_ALIASES[key]
        if key not in known:
            raise ConfigError(f"--param {given}: {method} has no parameter {given!r}; its "
                              f"parameters (with defaults) are: {listing}")
        if key in out:
            raise ConfigError(f"--param {given}: {key!r} is given twice (step and stride name "
                              "the same parameter, the grid's spacing)")
        if value is None and key in nullable:
            out[key] = None
            continue
        out[key] = _check_value(method, given, key, value, known[key])
    try:
        points = len(module.grid_points(**out))
    except ConfigError:
        raise
    except (TypeError, ValueError, ZeroDivisionError) as exc:
        raise ConfigError(f"--param for {method}: {out} do not give a descriptor grid ({exc})") from None
    if points < 1:
        raise ConfigError(f"--param for {method}: {out} leave no descriptor on the "
                          "208 x 117 frame; use a smaller border or step")
    return out


def _check_value(method: str, given: str, key: str, value, default):
    from edge.errors import ConfigError

    where = f"--param {given}={_describe_value(value)} ({method})"
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false")
        return value
    if key in _CHOICES:
        if value not in _CHOICES[key]:
            raise ConfigError(f"{where}: expected one of {', '.join(_CHOICES[key])}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer (default {default})")
    elif isinstance(default, float) or default is None:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number (default {_describe_value(default)})")
        if not math.isfinite(value):
            raise ConfigError(f"{where}: expected a finite number")
    elif isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a word (default {default!r})")
        return value
    low = _MINIMUM.get(key)
    if low is not None and value < low:
        raise ConfigError(f"{where}: must be {low:g} or more")
    return value
