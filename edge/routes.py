"""Names of routes and passes: the one place their rules are written.

A route or pass name becomes a file name (``<passes>/<route>_<time>.pass``,
``C2/C2_P05.pass``), so every name ``edge`` accepts from a user is checked
by :func:`check_name`: one safe path component.

Corridor routes are named ``C<n>`` (the RSM dataset's and the synthetic
world's corridors ``C1``, ``C2``, ...; ``n`` from 1) and their passes
``C<n>_P<pp>`` (``pp`` two digits or more, from 1)::

    >>> route_name(3), pass_name(3, 5)
    ('C3', 'C3_P05')
    >>> route_number("C3"), route_number("c3"), route_number("corridor-3")
    (3, 3, None)
    >>> spoken_route_name("C3"), spoken_route_name("north_wing")
    ('corridor 3', 'north wing')

:func:`route_number` returns ``None`` for a name that is not a corridor
route (any other safe name is a valid route too, just not a numbered
corridor); :func:`require_route_number` raises a
:class:`~edge.errors.ConfigError` naming the setting instead, for places
where only a corridor will do (the synthetic world).

Standard library only (no NumPy): cheap to import from the command line.
"""

from __future__ import annotations

import operator
import re

from edge.errors import ConfigError

#: The longest route or pass name (a pass directory may hold two: ``{route}_{time}``).
NAME_MAX = 64
_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")
_ROUTE = re.compile(r"[Cc]([0-9]+)")
_PASS_NO = re.compile(r"[Pp]([0-9]+)$")
_PASS = re.compile(r"[Cc]([0-9]+)_[Pp]([0-9]+)")


def check_name(what: str, value, advice: str = "", max_length: int = NAME_MAX) -> str:
    """``value`` if it is a safe name for a route or pass (one path component), else ConfigError.

    Allowed: letters, digits, ``_``, ``-`` and ``.`` (not first), no ``..``,
    1 to ``max_length`` characters.  ``what`` names the setting (``--route``,
    ``[output] route``) in the message; ``advice`` is appended to it.
    """
    text = value if isinstance(value, str) else None
    problem = None
    if text is None:
        problem = "expected a string"
    elif not text:
        problem = "it is empty"
    elif len(text) > max_length:
        problem = f"it is {len(text)} characters long (at most {max_length})"
    elif "/" in text or "\\" in text:
        problem = "it contains a path separator"
    elif ".." in text:
        problem = "it contains '..'"
    elif not _NAME.fullmatch(text):
        problem = "use letters, digits, '_', '-' and '.' (not first) only"
    if problem:
        shown = f"{what} {value!r}" if what.startswith("--") else f"{what} = {value!r}"
        raise ConfigError(f"{shown} is not a valid name: {problem}; a name becomes a "
                          f"file name, e.g. C1 or corridor-2{'; ' + advice if advice else ''}")
    return text


def _positive(text: str) -> int | None:
    number = int(text)
    return number if number >= 1 else None


def route_number(route) -> int | None:
    """``n`` of a corridor route ``"C<n>"`` (``"c<n>"`` too, ``n >= 1``); ``None`` for any other name."""
    m = _ROUTE.fullmatch(route) if isinstance(route, str) else None
    return _positive(m.group(1)) if m else None


def require_route_number(what: str, route) -> int:
    """``n`` of corridor route ``route`` (``"C<n>"``), or ConfigError naming the setting ``what``."""
    number = route_number(route)
    if number is None:
        raise ConfigError(f"{what} {route!r}: expected a corridor route C1, C2, ...")
    return number


def route_name(number: int) -> str:
    """The corridor route ``"C<number>"`` (``number`` from 1)."""
    return f"C{_check_number('corridor', number)}"


def pass_name(route: int, pass_no: int) -> str:
    """The pass id ``"C<route>_P<pp>"`` of pass ``pass_no`` (from 1) along corridor ``route`` (from 1)."""
    return f"{route_name(route)}_P{_check_number('pass', pass_no):02d}"


def pass_number(pass_id) -> int | None:
    """``pp`` of a pass id ending in ``P<pp>`` (``"C2_P05"`` -> 5, ``"summer_P3"`` -> 3); else ``None``."""
    m = _PASS_NO.search(pass_id) if isinstance(pass_id, str) else None
    return _positive(m.group(1)) if m else None


def parse_pass_name(pass_id) -> tuple[int, int] | None:
    """``(route, pass)`` numbers of a corridor pass id ``"C<n>_P<pp>"``; ``None`` for other names."""
    m = _PASS.fullmatch(pass_id) if isinstance(pass_id, str) else None
    if not m:
        return None
    route, pass_no = _positive(m.group(1)), _positive(m.group(2))
    return (route, pass_no) if route and pass_no else None


def spoken_route_name(route: str) -> str:
    """What to say for a route id: ``"C3"`` -> ``"corridor 3"``; others with ``_`` as spaces."""
    number = route_number(route)
    return f"corridor {number}" if number is not None else route.replace("_", " ")


def _check_number(what: str, number) -> int:
    try:
        value = operator.index(number)  # int or a NumPy integer, not a float
    except TypeError:
        value = None
    if value is None or isinstance(number, bool) or value < 1:
        raise ConfigError(f"{what} number {number!r}: expected an integer from 1")
    return value
