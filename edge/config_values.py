"""One value of a TOML configuration, checked against the type of its default.

Shared by the recorder's configuration (:mod:`edge.capture.config`) and the
wearer's speech configuration (:mod:`edge.speech.config`), which add their
own rules for strings (pins, choices) on top.
"""

from __future__ import annotations

import math

from edge.errors import ConfigError


def scalar(where: str, value, default):
    """``value`` as the type of ``default`` (bool, int, float or str), or a
    :class:`~edge.errors.ConfigError` naming ``where`` (e.g. ``"[speech] rate_wpm"``),
    the value and what was expected.  Integers are accepted for floats; an
    infinite, NaN or too large number is refused."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{where} = {value!r}: expected true or false")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} = {value!r}: expected an integer")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} = {value!r}: expected a number")
        try:
            number = float(value)
        except OverflowError:  # an integer too large for a float
            number = math.inf
        if not math.isfinite(number):
            raise ConfigError(f"{where} = {value!r}: expected a finite number "
                              "(not inf or nan; is the exponent a typo?)")
        return number
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {value!r}: expected a string")
        return value
    raise ConfigError(f"{where}: unsupported type")  # pragma: no cover
