"""One pass's scene: lit texture atlases of a corridor's surfaces, packed as mip levels, plus sprites.

Surfaces (``SURFACES``) and their atlas coordinates ``(u, v)`` in metres:

==========  ==========================  ==========================
surface     u (columns)                 v (rows)
==========  ==========================  ==========================
left wall   ``z - z_min``               ``y``
right wall  ``z - z_min``               ``y``
floor       ``z - z_min``               ``x + width/2``
ceiling     ``z - z_min``               ``x + width/2``
far end     ``x + width/2``             ``y``
near end    ``x + width/2``             ``y``
==========  ==========================  ==========================

Each atlas holds *radiance* (albedo x baked irradiance + emission, linear
light, float32) at :data:`~edge.synth.textures.TEXEL` metres per texel; its
mip pyramid (area-averaged halvings) is shelf-packed into one array so the
renderer samples every pixel with a single bilinear gather.  Sprites are
upright rectangles facing along the corridor (people, props), with RGBA
textures.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from edge.synth import textures as tx
from edge.synth.lighting import illumination_along, lightmaps
from edge.synth.world import CorridorSpec, PassConditions, Prop

SURFACES = ("left", "right", "floor", "ceiling", "far", "near")
MAX_LEVELS = 7


@dataclass
class Sprite:
    """An upright textured rectangle in the plane ``z``: ``x0..x1`` across, ``y0..y1`` up (metres).

    ``rgba`` is ``(h, w, 4) float32`` top-down, radiance in RGB (lit), alpha in 0..1.
    ``person`` is the index of the :class:`~edge.synth.world.Person` that moves it, or ``None``.
    """

    z: float
    x0: float
    x1: float
    y0: float
    y1: float
    rgba: np.ndarray
    person: int | None = None
    levels: list = field(default_factory=list)

    def __post_init__(self) -> None:
        import cv2

        if not self.levels:  # area-averaged halvings, for distant sprites
            self.levels = [self.rgba]
            while len(self.levels) < 4 and min(self.levels[-1].shape[:2]) >= 8:
                p = self.levels[-1]
                self.levels.append(cv2.resize(p, ((p.shape[1] + 1) // 2, (p.shape[0] + 1) // 2),
                                              interpolation=cv2.INTER_AREA))


@dataclass
class Scene:
    """What the renderer needs: geometry, packed mip atlas and lookup tables, sprites."""

    spec: CorridorSpec
    cond: PassConditions
    atlas: np.ndarray  # (rows * cols, 3) float32, the packed mip levels, flattened
    cols: int
    row_off: np.ndarray  # (6, L) int
    col_off: np.ndarray  # (6, L) int
    hgt: np.ndarray  # (6, L) int, texels
    wid: np.ndarray  # (6, L) int
    levels: int
    sprites: list[Sprite]
    person_light: np.ndarray  # (n_cells,) -> (3,) irradiance along z for moving people
    maps: dict


def _paint_wall(spec: CorridorSpec, cond: PassConditions, side: int, day: bool):
    s = tx.TEXEL
    rows, cols = int(round(spec.height / s)), int(round((spec.z_max - spec.z_min) / s))
    rng = np.random.default_rng([spec.seed, spec.index, 31 + side])
    alb = np.empty((rows, cols, 3), np.float32)
    mott = 0.93 + 0.1 * tx.value_noise((rows, cols), 40, rng) + 0.03 * tx.value_noise((rows, cols), 2, rng)
    alb[:] = np.asarray(spec.wall_rgb, np.float32) * mott[..., None]
    style = spec.seed % 3 if spec.index % 2 else (spec.seed + 1) % 3
    bounds = [0] + [int(round((p - spec.z_min) / s)) for p in spec.portals] + [cols]
    for k, (c0, c1) in enumerate(zip(bounds, bounds[1:], strict=False)):
        accent = np.asarray(spec.zone_rgb[k] if spec.zone_rgb else spec.accent_rgb, np.float32)
        if style == 1:  # dado: lower part in the zone's accent colour with a rail
            alb[: int(1.0 / s), c0:c1] = accent * mott[: int(1.0 / s), c0:c1, None]
            alb[int(1.0 / s) - 2:int(1.0 / s) + 2, c0:c1] = 0.6
        elif style == 2:  # a band at hand height
            alb[int(0.9 / s):int(1.05 / s), c0:c1] = accent
        elif k % 2:  # plain walls: every other zone slightly tinted
            alb[:, c0:c1] *= 0.85 + 0.3 * accent
    alb[: int(0.1 / s)] = 0.12  # skirting board
    emi = np.zeros_like(alb)
    model_seed = spec.seed * 7 + spec.index * 131 + 5
    small = ("socket", "switch", "vent", "callpoint", "pipe", "trunk", "sticker", "stain")
    order = sorted(range(len(spec.items)), key=lambda k: spec.items[k].kind not in small)
    for k in order:  # clutter first, so notices and doors hang over it
        it = spec.items[k]
        if it.side != side:
            continue
        c0, c1 = int(round((it.z0 - spec.z_min) / s)), int(round((it.z1 - spec.z_min) / s))
        r0, r1 = int(round(it.y0 / s)), min(int(round(it.y1 / s)), rows)
        c0, c1 = max(c0, 0), min(c1, cols)
        h, w = r1 - r0, c1 - c0
        if h <= 2 or w <= 2:
            continue
        seed = it.seed + 99991 if k in cond.replaced else it.seed
        patch, alpha, glow = None, None, None
        if it.kind == "door":
            patch = tx.door(h, w, spec.door_rgb, model_seed, k in cond.open_doors)
        elif it.kind == "plate":
            patch = tx.plate(h, w, seed)
        elif it.kind == "poster":
            patch = tx.poster(h, w, seed)
        elif it.kind == "board":
            patch = tx.board(h, w, seed)
        elif it.kind == "sign":
            patch = tx.fire_sign(h, w)
        elif it.kind == "exit":
            patch = tx.exit_sign(h, w)
            glow = 0.6 * patch
        elif it.kind == "extinguisher":
            patch, alpha = tx.extinguisher(h, w)
        elif it.kind == "window":
            patch, glow = tx.window(h, w, seed, day)
        elif it.kind in small:
            patch, alpha = tx.clutter(it.kind, h, w, seed, spec.wall_rgb)
        elif it.kind == "pillar":
            shade = 0.85 + 0.15 * np.sin(np.linspace(0.2, np.pi - 0.2, w, dtype=np.float32))
            patch = np.asarray(spec.wall_rgb, np.float32) * 1.05 * shade[None, :, None] * np.ones((h, 1, 1), np.float32)
            patch[-int(0.1 / s):] = 0.12
        if side > 0:  # seen from inside, +z runs leftwards on the right wall
            patch = patch[:, ::-1]
            alpha = None if alpha is None else alpha[:, ::-1]
            glow = None if glow is None else glow[:, ::-1]
        region = alb[r0:r1, c0:c1]
        if alpha is None:
            region[:] = patch[::-1]
        else:
            a = alpha[::-1, :, None]
            region[:] = a * patch[::-1] + (1 - a) * region
        if glow is not None:
            emi[r0:r1, c0:c1] = glow[::-1]
    return alb, emi


def _paint_floor(spec: CorridorSpec):
    s = tx.TEXEL
    rows, cols = int(round(spec.width / s)), int(round((spec.z_max - spec.z_min) / s))
    rng = np.random.default_rng([spec.seed, spec.index, 41])
    base = np.asarray(spec.floor_rgb, np.float32)
    scuff = 0.9 + 0.15 * tx.value_noise((rows, cols), 60, rng)
    fine = tx.value_noise((rows, cols), 1.2, rng)
    if spec.floor_style == 0:  # speckled vinyl, seams every 2 m
        v = scuff * (0.85 + 0.3 * fine)
        alb = base * v[..., None]
        alb[:, :: int(2.0 / s)] = base * 0.6
    elif spec.floor_style == 1:  # 50 cm tiles in two shades, grout lines
        n = int(0.5 / s)
        r, c = np.indices((rows, cols))
        checker = ((r // n + c // n) % 2).astype(np.float32)
        alb = base * ((0.8 + 0.35 * checker) * scuff * (0.95 + 0.1 * fine))[..., None]
        alb[(r % n == 0) | (c % n == 0)] = base * 0.55
    else:  # carpet with a border strip
        alb = base * (scuff * (0.7 + 0.6 * fine))[..., None]
        b = int(0.15 / s)
        alb[:b] *= 0.6
        alb[-b:] *= 0.6
    for _ in range(int((spec.z_max - spec.z_min) / 1.5)):  # scuffs, tape, patched spots
        r, c = int(rng.integers(0, rows)), int(rng.integers(0, cols))
        kind = rng.random()
        if kind < 0.5:
            rr, cc = int(rng.integers(3, 12)), int(rng.integers(5, 30))
            alb[max(r - rr, 0):r + rr, max(c - cc, 0):c + cc] *= float(rng.uniform(0.7, 0.9))
        elif kind < 0.7:
            alb[:, c:c + 2] = (0.8, 0.7, 0.1) if rng.random() < 0.5 else (0.85, 0.85, 0.85)
        else:
            n = int(rng.integers(10, 25))
            alb[r:r + n, c:c + n] = base * float(rng.uniform(0.6, 1.3))
    return alb.astype(np.float32)


def _paint_ceiling(spec: CorridorSpec, cond: PassConditions):
    s = tx.TEXEL
    rows, cols = int(round(spec.width / s)), int(round((spec.z_max - spec.z_min) / s))
    rng = np.random.default_rng([spec.seed, spec.index, 51])
    alb = np.full((rows, cols, 3), 0.85, np.float32) * (0.95 + 0.05 * tx.value_noise((rows, cols), 3, rng))[..., None]
    n = int(0.6 / s)
    alb[::n] = 0.55
    alb[:, ::n] = 0.55
    emi = np.zeros_like(alb)
    hw = spec.width / 2
    light = np.asarray(spec.light_rgb, np.float32) * 3.0 * cond.light_gain
    for z, on in zip(spec.light_z, cond.lights_on, strict=True):
        c0, c1 = int((z - 0.6 - spec.z_min) / s), int((z + 0.6 - spec.z_min) / s)
        r0, r1 = int((hw - 0.3) / s), int((hw + 0.3) / s)
        c0, c1 = max(c0, 0), min(c1, cols)
        alb[r0:r1, c0:c1] = 0.7
        alb[r0:r1, c0:c1:3] = 0.5  # diffuser louvres
        if on:
            emi[r0:r1, c0:c1] = light
            emi[r0:r1, c0:c1:3] = light * 0.7
    for _ in range(int((spec.z_max - spec.z_min) / 4)):  # detectors and sprinklers
        r, c = int(rng.integers(4, rows - 4)), int(rng.integers(4, cols - 4))
        alb[r - 2:r + 2, c - 2:c + 2] = 0.95 if rng.random() < 0.5 else 0.3
    return alb, emi


def _paint_end(spec: CorridorSpec, style: int, day: bool, seed: int):
    s = tx.TEXEL
    rows, cols = int(round(spec.height / s)), int(round(spec.width / s))
    alb = np.empty((rows, cols, 3), np.float32)
    alb[:] = np.asarray(spec.wall_rgb, np.float32) * 0.95
    alb[: int(0.1 / s)] = 0.12
    emi = np.zeros_like(alb)
    w = cols
    if style == 0:  # double doors with vision panels
        d = tx.door(int(2.1 / s), w // 2 - 4, spec.accent_rgb, seed, False)
        alb[: d.shape[0], 4:4 + d.shape[1]] = d[::-1]
        alb[: d.shape[0], w // 2:w // 2 + d.shape[1]] = d[::-1, ::-1]
    elif style == 1:  # a tall window
        a, e = tx.window(int(1.6 / s), w - 20, seed, day)
        r0 = int(0.8 / s)
        alb[r0:r0 + a.shape[0], 10:10 + a.shape[1]] = a[::-1]
        emi[r0:r0 + a.shape[0], 10:10 + a.shape[1]] = e[::-1]
    else:  # a notice board and an exit sign
        b = tx.board(int(0.9 / s), w // 2, seed)
        r0 = int(1.0 / s)
        alb[r0:r0 + b.shape[0], w // 4:w // 4 + b.shape[1]] = b[::-1]
        e = tx.exit_sign(int(0.2 / s), int(0.4 / s))
        r0 = int(2.2 / s)
        alb[r0:r0 + e.shape[0], w // 2 - e.shape[1] // 2:w // 2 + e.shape[1] - e.shape[1] // 2] = e[::-1]
    return alb, emi


def _lit(alb: np.ndarray, emi: np.ndarray | None, irr: np.ndarray) -> np.ndarray:
    import cv2

    e = cv2.resize(irr, (alb.shape[1], alb.shape[0]), interpolation=cv2.INTER_LINEAR)
    out = alb * e
    if emi is not None:
        out += emi
    return out.astype(np.float32)


def _pack(images: list[np.ndarray]):
    """Shelf-pack the mip pyramids of ``images``; returns (atlas, cols, offsets...)."""
    import cv2

    pyramids = []
    for img in images:
        levels = [img]
        while len(levels) < MAX_LEVELS and min(levels[-1].shape[:2]) >= 4:
            p = levels[-1]
            levels.append(cv2.resize(p, ((p.shape[1] + 1) // 2, (p.shape[0] + 1) // 2),
                                     interpolation=cv2.INTER_AREA))
        while len(levels) < MAX_LEVELS:
            levels.append(levels[-1])
        pyramids.append(levels)
    cols = max(img.shape[1] for img in images)
    n, L = len(images), MAX_LEVELS
    row_off, col_off = np.zeros((n, L), np.int64), np.zeros((n, L), np.int64)
    hgt, wid = np.zeros((n, L), np.int64), np.zeros((n, L), np.int64)
    placed, shelf_top, shelf_h, x = {}, 0, 0, 0
    for i, levels in enumerate(pyramids):
        for lv, p in enumerate(levels):
            key = id(p)
            if key in placed:
                r, c = placed[key]
            else:
                h, w = p.shape[:2]
                if x + w > cols:
                    shelf_top, shelf_h, x = shelf_top + shelf_h, 0, 0
                r, c = shelf_top, x
                x += w
                shelf_h = max(shelf_h, h)
                placed[key] = (r, c)
            row_off[i, lv], col_off[i, lv] = r, c
            hgt[i, lv], wid[i, lv] = p.shape[:2]
    atlas = np.zeros((shelf_top + shelf_h, cols, 3), np.float32)
    for i, levels in enumerate(pyramids):
        for lv, p in enumerate(levels):
            atlas[row_off[i, lv]:row_off[i, lv] + p.shape[0], col_off[i, lv]:col_off[i, lv] + p.shape[1]] = p
    return atlas, cols, row_off, col_off, hgt, wid


def _prop_sprite(spec: CorridorSpec, maps, p: Prop) -> Sprite:
    s = tx.TEXEL
    h, w = max(4, int(p.height / s)), max(4, int(p.width / s))
    alb, a = tx.prop(p.kind, h, w, p.seed)
    rgba = np.concatenate([alb * illumination_along(spec, maps, p.z), a[..., None]], -1)
    return Sprite(p.z, p.x - p.width / 2, p.x + p.width / 2, 0.0, p.height, rgba.astype(np.float32))


def _portal_sprite(spec: CorridorSpec, maps, zp: float) -> Sprite:
    """A fire-door frame across the corridor at ``zp``: jambs, a lintel, doors held open."""
    s = tx.TEXEL
    h, w = int(round(spec.height / s)), int(round(spec.width / s))
    alb = np.empty((h, w, 3), np.float32)
    alb[:] = np.asarray(spec.wall_rgb, np.float32) * 0.9
    a = np.ones((h, w), np.float32)
    jamb, top = int(0.14 / s), h - int(2.1 / s)
    a[top:, jamb:w - jamb] = 0
    alb[top:, :jamb] = alb[top:, w - jamb:] = np.asarray(spec.door_rgb, np.float32) * 0.6
    alb[top - 3:top, jamb:w - jamb] = 0.2
    sign = tx.exit_sign(int(0.2 / s), int(0.4 / s))
    r0, c0 = max(top - 3 - sign.shape[0] - 2, 0), w // 2 - sign.shape[1] // 2
    alb[r0:r0 + sign.shape[0], c0:c0 + sign.shape[1]] = sign
    hw = spec.width / 2
    rgba = np.concatenate([alb * illumination_along(spec, maps, zp), a[..., None]], -1)
    return Sprite(zp, -hw, hw, 0.0, spec.height, rgba.astype(np.float32))


def build_scene(spec: CorridorSpec, cond: PassConditions) -> Scene:
    """Paint, light and pack the corridor ``spec`` as it is during one pass (``cond``)."""
    day = cond.lighting.startswith("day")
    maps = lightmaps(spec, cond)
    left = _lit(*_paint_wall(spec, cond, -1, day), maps["left"])
    right = _lit(*_paint_wall(spec, cond, 1, day), maps["right"])
    floor = _lit(_paint_floor(spec), None, maps["floor"])
    ceiling = _lit(*_paint_ceiling(spec, cond), maps["ceiling"])
    far = _lit(*_paint_end(spec, spec.end_style, day, spec.seed + 17 * spec.index + 1), maps["far"])
    near = _lit(*_paint_end(spec, (spec.end_style + 1) % 3, day, spec.seed + 17 * spec.index + 2), maps["near"])
    near = np.ascontiguousarray(near[:, ::-1])  # seen from inside, looking back
    atlas, cols, ro, co, hg, wd = _pack([left, right, floor, ceiling, far, near])
    sprites = [_prop_sprite(spec, maps, p) for p in cond.props]
    sprites += [_portal_sprite(spec, maps, zp) for zp in spec.portals]
    s = tx.TEXEL
    for k, person in enumerate(cond.people):
        h, w = int(person.height / s), int(0.5 / s)
        alb, a = tx.person(h, w, person.seed)
        sprites.append(Sprite(person.z0, -0.25, 0.25, 0.0, person.height,
                              np.concatenate([alb, a[..., None]], -1).astype(np.float32), person=k))
    ncell = maps["left"].shape[1]
    zc = spec.z_min + (np.arange(ncell) + 0.5) * 0.1
    person_light = np.stack([illumination_along(spec, maps, z) for z in zc])
    return Scene(spec, cond, atlas.reshape(-1, 3), cols, ro, co, hg, wd, MAX_LEVELS, sprites,
                 person_light.astype(np.float32), maps)
