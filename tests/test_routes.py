"""The name rules of routes and passes: ``edge.routes``."""

from __future__ import annotations

import subprocess
import sys

import pytest

from edge.errors import ConfigError
from edge.routes import (
    NAME_MAX,
    check_name,
    parse_pass_name,
    pass_name,
    pass_number,
    require_route_number,
    route_name,
    route_number,
    spoken_route_name,
)

pytestmark = pytest.mark.device


@pytest.mark.parametrize("route, number", [("C1", 1), ("C3", 3), ("c3", 3), ("C12", 12), ("C03", 3)])
def test_route_number_of_corridor_routes(route, number):
    assert route_number(route) == number
    assert require_route_number("--route", route) == number


@pytest.mark.parametrize("route", ["C0", "C", "3", "CC3", "C3a", " C3", "C3_P01", "corridor-3", "R1",
                                   "C-1", "C٣", "", None, 3])
def test_other_names_are_not_corridor_routes(route):
    assert route_number(route) is None
    with pytest.raises(ConfigError, match=r"--route .*expected a corridor route C1, C2"):
        require_route_number("--route", route)


def test_names_round_trip():
    assert route_name(3) == "C3" and pass_name(3, 5) == "C3_P05" and pass_name(2, 123) == "C2_P123"
    for n in (1, 7, 99):
        assert route_number(route_name(n)) == n
        assert parse_pass_name(pass_name(n, n + 1)) == (n, n + 1)
        assert pass_number(pass_name(n, n + 1)) == n + 1


@pytest.mark.parametrize("bad", [0, -1, 1.0, True, "3", None])
def test_route_and_pass_names_need_numbers_from_one(bad):
    with pytest.raises(ConfigError, match="expected an integer from 1"):
        route_name(bad)
    with pytest.raises(ConfigError, match="expected an integer from 1"):
        pass_name(1, bad)


def test_numpy_integers_are_numbers():
    np = pytest.importorskip("numpy")
    assert route_name(np.int64(4)) == "C4" and pass_name(np.int32(4), np.int64(2)) == "C4_P02"


def test_pass_numbers():
    assert pass_number("C2_P05") == 5 and pass_number("summer_P3") == 3
    assert pass_number("C2") is None and pass_number("C2_P00") is None and pass_number(None) is None
    assert parse_pass_name("C2_P05") == (2, 5)
    assert parse_pass_name("summer_P3") is None and parse_pass_name("C0_P01") is None


def test_spoken_route_names():
    assert spoken_route_name("C3") == "corridor 3" and spoken_route_name("c12") == "corridor 12"
    assert spoken_route_name("north_wing") == "north wing" and spoken_route_name("C0") == "C0"


@pytest.mark.parametrize("name", ["C1", "corridor-2", "R_3.b", "7", "x" * NAME_MAX])
def test_safe_names(name):
    assert check_name("--route", name) == name


@pytest.mark.parametrize("name", ["../x", "a/b", "..", ".", "", ".hidden", "a..b", "x" * (NAME_MAX + 1),
                                  "C 1", "C1\n", "-C1", "C1\\x", "é", 3, None])
def test_unsafe_names(name):
    with pytest.raises(ConfigError, match="not a valid name"):
        check_name("--route", name)


def test_messages_name_the_setting():
    with pytest.raises(ConfigError, match=r"^--route 'a/b' is not a valid name: it contains a path "
                                          r"separator; .*; name the corridor"):
        check_name("--route", "a/b", "name the corridor")
    with pytest.raises(ConfigError, match=r"^\[output\] route = '\.\.' is not a valid name"):
        check_name("[output] route", "..")


def test_the_same_rules_everywhere():
    from edge.capture import config
    from edge.importers.common import check_pass_name
    from edge.synth.site import pass_id

    assert config.check_name is check_name
    with pytest.raises(ConfigError, match="not a valid name"):
        check_pass_name("--route", "../up", "")
    assert pass_id(1, 4) == pass_name(2, 5) == "C2_P05"


def test_cheap_to_import():
    code = "import sys, edge.routes; print(sorted(m for m in ('numpy', 'cv2', 'edge.capture') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
