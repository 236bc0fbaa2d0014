"""The synthetic building's layout, textures, lighting and ray caster."""

from __future__ import annotations

import numpy as np
import pytest

from edge.synth.render import Intrinsics, Renderer
from edge.synth.scene import SURFACES, build_scene
from edge.synth.world import build_corridor, pass_conditions


@pytest.fixture(scope="module")
def spec():
    return build_corridor(0, 14.0, seed=4)


@pytest.fixture(scope="module")
def scene(spec):
    return build_scene(spec, pass_conditions(spec, 0, 4, 20.0, lambda t: 0.7 * t))


def test_layout_is_deterministic_and_inside_the_corridor(spec):
    again = build_corridor(0, 14.0, seed=4)
    assert again == spec
    assert build_corridor(0, 14.0, seed=5) != spec
    for it in spec.items:
        assert it.side in (-1, 1)
        assert spec.z_min <= it.z0 < it.z1 <= spec.z_max + 1e-9
        assert 0 <= it.y0 < it.y1 <= spec.height + 1e-9
    kinds = {it.kind for it in spec.items}
    assert {"door", "poster"} <= kinds


def test_walls_items_do_not_overlap(spec):
    for side in (-1, 1):
        spans = sorted((it.z0, it.z1, it.kind) for it in spec.items if it.side == side
                       and it.kind in ("door", "window", "pillar", "board", "poster"))
        for (a0, a1, ka), (b0, b1, kb) in zip(spans, spans[1:], strict=False):
            assert a1 <= b0 + 1e-9, (ka, a0, a1, kb, b0, b1)


def test_doors_share_one_model(spec, scene):
    """The repeated door model makes places ambiguous: two closed doors look identical."""
    from edge.synth import textures as tx

    doors = [it for it in spec.items if it.kind == "door"]
    assert len(doors) >= 3
    seed = spec.seed * 7 + spec.index * 131 + 5
    a = tx.door(100, 45, spec.door_rgb, seed, False)
    b = tx.door(100, 45, spec.door_rgb, seed, False)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, tx.door(100, 45, spec.door_rgb, seed, True))


def test_conditions_vary_between_passes(spec):
    conds = [pass_conditions(spec, p, 3, 20.0, lambda t: 0.7 * t) for p in range(12)]
    assert len({c.lighting for c in conds}) >= 2
    assert len({c.props for c in conds}) >= 2
    assert any(c.people for c in conds)
    assert pass_conditions(spec, 2, 3, 20.0, lambda t: 0.7 * t) == conds[2]


def test_a_pass_lighting_can_be_chosen(spec):
    from edge.errors import ConfigError
    from edge.synth.site import planned_passes, resolve

    for lighting in ("day", "night_lights_off"):
        cond = pass_conditions(spec, 2, 3, 20.0, lambda t: 0.7 * t, lighting=lighting)
        assert cond.lighting == lighting
    dark = pass_conditions(spec, 2, 3, 20.0, lambda t: 0.7 * t, lighting="night_lights_off")
    assert not all(dark.lights_on)
    with pytest.raises(ConfigError, match="lighting 'dusk'"):
        pass_conditions(spec, 2, 3, 20.0, lambda t: 0.7 * t, lighting="dusk")
    with pytest.raises(ConfigError, match="for each of the 2 passes"):
        resolve(1, 2, 0, "mini", None, None, None, ["day"])
    assert resolve(1, 2, 0, "mini", None, None, None, ["day", "night"])["lighting"] == ["day", "night"]
    assert "lighting" not in resolve(1, 2, 0, "mini", None, None, None)
    assert len(planned_passes(1, 2, 0, lighting=["day", "night"])) == 2


@pytest.mark.parametrize("yaw, pitch, expect_surface, expect_t", [
    (-np.pi / 2, 0.0, "left", "hw"),        # facing the left wall
    (np.pi / 2, 0.0, "right", "hw"),        # facing the right wall
    (0.0, -np.pi / 2 + 1e-3, "floor", "y"),  # looking down
    (0.0, np.pi / 2 - 1e-3, "ceiling", "h-y"),
    (0.0, 0.0, "far", "far"),
])
def test_ray_caster_hits_the_box_analytically(spec, scene, yaw, pitch, expect_surface, expect_t):
    r = Renderer(scene, Intrinsics(33, 19, 60.0))
    x, y, z = 0.0, 1.4, 3.3
    if spec.pillar_depth and expect_surface in ("left", "right"):
        for a, b in spec.pillars(-1 if expect_surface == "left" else 1):
            if a - 0.5 < z < b + 0.5:
                z = b + 0.6
    hit = r.cast((x, y, z, yaw, pitch, 0.0))
    c = 9 * 33 + 16  # the centre pixel
    assert SURFACES[hit["surface"][c]] == expect_surface
    want = {"hw": spec.width / 2, "y": y, "h-y": spec.height - y, "far": spec.z_max - z}[expect_t]
    assert hit["t"][c] == pytest.approx(want, rel=1e-3)


def test_pillar_front_face_is_closer_than_the_wall(spec, scene):
    assert spec.pillar_depth, "the fixture corridor (seed 4) is expected to have pillars"
    a, b = spec.pillars(1)[0]
    r = Renderer(scene, Intrinsics(33, 19, 60.0))
    hit = r.cast((0.0, 1.4, (a + b) / 2, np.pi / 2, 0.0, 0.0))
    assert hit["t"][9 * 33 + 16] == pytest.approx(spec.width / 2 - spec.pillar_depth, rel=1e-3)


def test_renders_any_resolution_deterministically(scene):
    pose = (0.1, 1.3, 2.0, 0.05, -0.03, 0.01)
    for w, h in ((64, 36), (208, 117)):
        r = Renderer(scene, Intrinsics(w, h, 60.0))
        img = r.render(pose, 1.0)
        assert img.shape == (h, w, 3) and img.dtype == np.float32
        assert np.isfinite(img).all() and img.min() >= 0 and img.mean() > 0.01
        assert np.array_equal(img, r.render(pose, 1.0))
