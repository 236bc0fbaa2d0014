"""Procedural textures: the painted content of walls, floors, ceilings and sprites.

Every painter returns a *top-down* patch (row 0 at the top, as an image is
drawn) of linear-light albedo ``(h, w, 3) float32`` in 0..1, optionally with
an alpha mask ``(h, w) float32`` and an emission patch (windows, light
panels).  Sizes are in texels; :data:`TEXEL` metres per texel.  All content
is drawn from the ``seed`` it is given, so the same item looks the same in
every pass (a door model is one seed shared by all the doors of a corridor).
"""

from __future__ import annotations

import numpy as np

#: Metres per texel of every surface atlas.
TEXEL = 0.02


def value_noise(shape: tuple[int, int], cell: float, rng: np.random.Generator) -> np.ndarray:
    """Smooth noise in ``[0, 1]`` of ``shape`` (rows, cols) with features about ``cell`` texels wide."""
    import cv2

    h, w = shape
    small = rng.random((max(2, int(h / cell) + 2), max(2, int(w / cell) + 2))).astype(np.float32)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC).clip(0, 1)


def _rect(img, r0, r1, c0, c1, rgb):
    img[max(r0, 0):max(r1, 0), max(c0, 0):max(c1, 0)] = rgb


def _text_lines(img, rng, r0, r1, c0, c1, ink, line=3, gap=3):
    """Rows of short dark dashes: text seen from a few metres away."""
    r = r0
    while r + line <= r1:
        c = c0
        end = c1 - int(rng.integers(0, max(1, (c1 - c0) // 3)))
        while c < end:
            wlen = int(rng.integers(2, 7))
            _rect(img, r, r + line, c, min(c + wlen, end), ink)
            c += wlen + 1
        r += line + gap


def door(h: int, w: int, rgb, model_seed: int, is_open: bool) -> np.ndarray:
    """A door in its frame; every door of one ``model_seed`` is identical (unless open)."""
    rng = np.random.default_rng(model_seed)
    img = np.empty((h, w, 3), np.float32)
    img[:] = np.float32(0.18) + rng.uniform(0, 0.12)  # frame
    f = max(2, w // 20)
    leaf = img[f:, f:w - f]
    if is_open:
        leaf[:] = 0.05 + 0.04 * value_noise(leaf.shape[:2], 6, np.random.default_rng(model_seed + 1))[..., None]
        return img
    grain = value_noise(leaf.shape[:2], 4, rng)
    leaf[:] = np.asarray(rgb, np.float32) * (0.9 + 0.2 * grain[..., None])
    lh, lw = leaf.shape[:2]
    if rng.random() < 0.8:  # vision panel
        _rect(leaf, int(lh * 0.12), int(lh * 0.45), int(lw * 0.35), int(lw * 0.55), (0.12, 0.14, 0.17))
    hs = 1 if rng.random() < 0.5 else -1
    hc = int(lw * (0.85 if hs > 0 else 0.1))
    _rect(leaf, int(lh * 0.5), int(lh * 0.53), hc - 4, hc + 4, (0.7, 0.7, 0.72))
    _rect(leaf, int(lh * 0.87), lh, 0, lw, (0.55, 0.56, 0.58))  # kick plate
    return img


def plate(h: int, w: int, seed: int) -> np.ndarray:
    """A room-number plate with its own number."""
    import cv2

    rng = np.random.default_rng(seed)
    img = np.empty((h, w, 3), np.uint8)
    light = rng.random() < 0.5
    img[:] = (217, 217, 217) if light else (25, 50, 115)
    ink = (12, 12, 12) if light else (242, 242, 242)
    cv2.putText(img, str(int(rng.integers(100, 999))), (1, h - 2), cv2.FONT_HERSHEY_PLAIN,
                h / 14, ink, 1)
    return img.astype(np.float32) / 255


def poster(h: int, w: int, seed: int) -> np.ndarray:
    """A poster: coloured ground, bold shapes and text."""
    import cv2

    rng = np.random.default_rng(seed)
    img = np.empty((h, w, 3), np.float32)
    img[:] = rng.uniform(0.05, 0.95, 3)
    for _ in range(int(rng.integers(2, 6))):
        col = tuple(float(c) for c in rng.uniform(0.0, 1.0, 3))
        kind = rng.integers(3)
        if kind == 0:
            cv2.circle(img, (int(rng.integers(w)), int(rng.integers(h))),
                       int(rng.integers(w // 8 + 1, w // 2 + 2)), col, -1)
        elif kind == 1:
            r0, c0 = int(rng.integers(h)), int(rng.integers(w))
            _rect(img, r0, r0 + int(rng.integers(3, h // 2 + 4)), c0, c0 + int(rng.integers(3, w)), col)
        else:
            r0 = int(rng.integers(h))
            _rect(img, r0, r0 + int(rng.integers(2, 8)), 0, w, col)
    ink = (0.02, 0.02, 0.02) if img.mean() > 0.45 else (0.97, 0.97, 0.97)
    _text_lines(img, rng, int(h * 0.72), h - 3, 3, w - 3, ink)
    _rect(img, 2, 7, 3, int(w * 0.8), ink)  # headline
    return img


def board(h: int, w: int, seed: int) -> np.ndarray:
    """A cork notice board in an aluminium frame with pinned sheets."""
    rng = np.random.default_rng(seed)
    img = np.empty((h, w, 3), np.float32)
    img[:] = (0.7, 0.7, 0.72)
    cork = img[2:-2, 2:-2]
    speck = value_noise(cork.shape[:2], 1.5, rng)
    cork[:] = np.array([0.55, 0.38, 0.22], np.float32) * (0.8 + 0.35 * speck[..., None])
    ch, cw = cork.shape[:2]
    for _ in range(int(rng.integers(3, 10))):
        sh, sw = int(rng.integers(10, 21)), int(rng.integers(8, 16))
        r0, c0 = int(rng.integers(0, max(ch - sh, 1))), int(rng.integers(0, max(cw - sw, 1)))
        paper = rng.choice([(0.92, 0.92, 0.9), (0.95, 0.9, 0.55), (0.6, 0.8, 0.95), (0.95, 0.7, 0.75)])
        _rect(cork, r0, r0 + sh, c0, c0 + sw, paper)
        _text_lines(cork, rng, r0 + 2, r0 + sh - 1, c0 + 1, c0 + sw - 1, (0.15, 0.15, 0.2), 1, 1)
    return img


def fire_sign(h: int, w: int) -> np.ndarray:
    """The red 'fire extinguisher' sign above an extinguisher."""
    img = np.empty((h, w, 3), np.float32)
    img[:] = (0.75, 0.05, 0.04)
    _rect(img, h // 4, h - 2, w // 2 - 2, w // 2 + 2, (0.95, 0.95, 0.95))
    _rect(img, h // 4, h // 4 + 3, w // 2 - 5, w // 2 + 5, (0.95, 0.95, 0.95))
    return img


def exit_sign(h: int, w: int) -> np.ndarray:
    """A green emergency-exit sign (running figure and arrow, schematically)."""
    img = np.empty((h, w, 3), np.float32)
    img[:] = (0.05, 0.55, 0.2)
    _rect(img, 2, h - 2, 3, 6, (0.95, 0.95, 0.95))
    _rect(img, h // 2 - 1, h // 2 + 1, 8, w - 4, (0.95, 0.95, 0.95))
    _rect(img, h // 2 - 3, h // 2 + 3, w - 7, w - 4, (0.95, 0.95, 0.95))
    return img


def extinguisher(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """A red extinguisher with a black head and hose; returns ``(albedo, alpha)``."""
    img = np.zeros((h, w, 3), np.float32)
    alpha = np.zeros((h, w), np.float32)
    c0, c1 = w // 5, w - w // 5
    shade = 0.6 + 0.4 * np.sin(np.linspace(0, np.pi, c1 - c0, dtype=np.float32))
    img[h // 6:, c0:c1] = np.array([0.7, 0.04, 0.03], np.float32) * shade[None, :, None]
    alpha[h // 6:, c0:c1] = 1
    img[: h // 6, w // 3:w - w // 3] = 0.05
    alpha[: h // 6, w // 3:w - w // 3] = 1
    img[h // 8:h // 2, c1:c1 + 2] = 0.04
    alpha[h // 8:h // 2, c1:c1 + 2] = 1
    return img, alpha


def window(h: int, w: int, seed: int, day: bool) -> tuple[np.ndarray, np.ndarray]:
    """A window: white frame and glass; returns ``(albedo, emission)``.

    By day the glass shows a bright sky above a darker facade and trees; by
    night it is nearly black with faint reflections.
    """
    rng = np.random.default_rng(seed)
    alb = np.empty((h, w, 3), np.float32)
    alb[:] = 0.8
    emi = np.zeros((h, w, 3), np.float32)
    f = 3
    glass = (slice(f, h - f), slice(f, w - f))
    alb[glass] = 0.04
    gh, gw = h - 2 * f, w - 2 * f
    if day:
        sky = np.linspace(2.6, 1.8, gh, dtype=np.float32)[:, None, None] * np.array([0.8, 0.9, 1.05], np.float32)
        out = np.broadcast_to(sky, (gh, gw, 3)).copy()
        horizon = int(gh * rng.uniform(0.45, 0.75))
        facade = value_noise((gh - horizon, gw), 5, rng)[..., None]
        out[horizon:] = np.array([0.55, 0.5, 0.45], np.float32) * (0.5 + facade)
        trees = value_noise((gh, gw), 8, rng) > 0.62
        out[trees & (np.arange(gh)[:, None] > horizon * 0.6)] = (0.25, 0.35, 0.15)
        emi[glass] = out
    else:
        emi[glass] = 0.02 + 0.03 * value_noise((gh, gw), 10, rng)[..., None]
    alb[h // 2 - 1:h // 2 + 1] = 0.8  # transom
    emi[h // 2 - 1:h // 2 + 1] = 0
    return alb, emi


def person(h: int, w: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A person seen from the front or back; returns ``(albedo, alpha)`` of ``(h, w)``."""
    import cv2

    rng = np.random.default_rng(seed)
    img = np.zeros((h, w, 3), np.float32)
    a = np.zeros((h, w), np.float32)
    skin = rng.choice([(0.85, 0.65, 0.5), (0.55, 0.38, 0.25), (0.35, 0.22, 0.14), (0.9, 0.75, 0.62)])
    shirt = tuple(float(c) for c in rng.uniform(0.05, 0.9, 3))
    trousers = tuple(float(c) for c in rng.uniform(0.03, 0.4, 3))
    hair = tuple(float(c) for c in rng.uniform(0.02, 0.35, 3))
    cx = w // 2
    hr = max(2, int(h * 0.065))
    for col, alpha_val, draw in (
        (trousers, 1, lambda im, c: (cv2.rectangle(im, (cx - w // 4, int(h * 0.5)), (cx - 1, h - 3), c, -1),
                                     cv2.rectangle(im, (cx + 1, int(h * 0.5)), (cx + w // 4, h - 3), c, -1))),
        (shirt, 1, lambda im, c: cv2.rectangle(im, (cx - int(w * 0.32), int(h * 0.16)), (cx + int(w * 0.32), int(h * 0.55)), c, -1)),
        (shirt, 1, lambda im, c: (cv2.rectangle(im, (cx - int(w * 0.45), int(h * 0.18)), (cx - int(w * 0.33), int(h * 0.5)), c, -1),
                                  cv2.rectangle(im, (cx + int(w * 0.33), int(h * 0.18)), (cx + int(w * 0.45), int(h * 0.5)), c, -1))),
        (skin, 1, lambda im, c: cv2.circle(im, (cx, int(h * 0.09)), hr, c, -1)),
        (hair, 1, lambda im, c: cv2.ellipse(im, (cx, int(h * 0.08)), (hr, hr), 0, 180, 360, c, -1)),
        ((0.05, 0.05, 0.05), 1, lambda im, c: cv2.rectangle(im, (cx - w // 4, h - 4), (cx + w // 4, h - 1), c, -1)),
    ):
        draw(img, col)
        draw(a, alpha_val)
    return img, a


def prop(kind: str, h: int, w: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A floor-standing object (bin, chair, boxes, plant, cabinet, trolley, wet-floor sign)."""
    import cv2

    rng = np.random.default_rng(seed)
    img = np.zeros((h, w, 3), np.float32)
    a = np.zeros((h, w), np.float32)
    col = tuple(float(c) for c in rng.uniform(0.1, 0.8, 3))

    def box(r0, r1, c0, c1, c):
        img[r0:r1, c0:c1] = c
        a[r0:r1, c0:c1] = 1

    if kind == "bin":
        box(int(h * 0.1), h, w // 8, w - w // 8, col)
        box(0, int(h * 0.12), 0, w, tuple(0.7 * np.asarray(col)))
    elif kind == "chair":
        box(0, int(h * 0.5), w // 8, w - w // 8, col)
        box(int(h * 0.5), int(h * 0.58), 0, w, tuple(0.8 * np.asarray(col)))
        box(int(h * 0.58), h, 1, 4, (0.2, 0.2, 0.2))
        box(int(h * 0.58), h, w - 4, w - 1, (0.2, 0.2, 0.2))
    elif kind == "boxes":
        for r0 in range(0, h - 4, max(h // 3, 4)):
            off = int(rng.integers(-3, 4))
            box(r0, min(r0 + h // 3, h), max(off, 0), min(w + off, w), (0.55, 0.4, 0.22))
            box(r0 + 1, r0 + 3, 0, w, (0.4, 0.28, 0.15))
    elif kind == "plant":
        box(int(h * 0.65), h, w // 4, w - w // 4, (0.45, 0.25, 0.15))
        for _ in range(14):
            cv2.circle(img, (int(rng.integers(w)), int(rng.integers(int(h * 0.7)))), max(2, w // 6),
                       (0.1, float(rng.uniform(0.25, 0.5)), 0.08), -1)
        a[:] = np.maximum(a, (img.sum(2) > 0).astype(np.float32))
    elif kind == "cabinet":
        box(0, h, 0, w, (0.55, 0.56, 0.58))
        for r in range(h // 4, h, h // 4):
            box(r - 1, r + 1, 0, w, (0.3, 0.3, 0.32))
    elif kind == "trolley":
        box(int(h * 0.55), h - 3, 0, w, (0.9, 0.75, 0.05))
        box(0, int(h * 0.55), w - 4, w - 1, (0.3, 0.3, 0.3))
        box(h - 3, h, 2, w - 2, (0.05, 0.05, 0.05))
    else:  # wet-floor A-frame sign
        for r in range(h):
            half = int((w / 2) * (0.3 + 0.7 * r / h))
            box(r, r + 1, w // 2 - half, w // 2 + half, (0.95, 0.8, 0.05))
        _rect(img, h // 3, h // 3 + 4, w // 3, w - w // 3, (0.05, 0.05, 0.05))
    return img, a


def clutter(kind: str, h: int, w: int, seed: int, wall_rgb) -> tuple[np.ndarray, np.ndarray]:
    """Small wall fittings (see :class:`edge.synth.world.Item`); returns ``(albedo, alpha)``."""
    rng = np.random.default_rng(seed)
    img = np.empty((h, w, 3), np.float32)
    a = np.ones((h, w), np.float32)
    white = (0.88, 0.88, 0.86)
    if kind in ("socket", "switch"):
        img[:] = white
        img[0], img[-1], img[:, 0], img[:, -1] = 0.6, 0.6, 0.6, 0.6
        if kind == "socket":
            _rect(img, h // 4, h // 2, w // 4, w // 4 + 1, 0.1)
            _rect(img, h // 4, h // 2, 3 * w // 4 - 1, 3 * w // 4, 0.1)
        else:
            _rect(img, h // 4, 3 * h // 4, w // 3, 2 * w // 3, 0.7)
    elif kind == "vent":
        img[:] = 0.7
        img[1::2] = 0.25
    elif kind == "callpoint":
        img[:] = (0.8, 0.05, 0.05)
        _rect(img, h // 4, 3 * h // 4, w // 4, 3 * w // 4, 0.9)
    elif kind == "pipe":
        img[:] = np.linspace(0.35, 0.8, w, dtype=np.float32)[None, :, None]
        for r in range(int(rng.integers(10, 40)), h, int(rng.integers(30, 60))):
            img[r:r + 2] = 0.3  # brackets
    elif kind == "trunk":
        img[:] = white
        img[-1] = 0.55
    elif kind == "sticker":
        img[:] = rng.uniform(0.1, 0.95, 3)
        _text_lines(img, rng, 1, h - 1, 1, w - 1, (0.1, 0.1, 0.1), 1, 1)
    else:  # stain: a soft darker blotch of the wall's own colour
        blot = value_noise((h, w), 6, rng)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        fall = np.clip(1 - ((yy - h / 2) ** 2 / (h / 2) ** 2 + (xx - w / 2) ** 2 / (w / 2) ** 2), 0, 1)
        a = (fall * blot * float(rng.uniform(0.4, 0.9))).astype(np.float32)
        img[:] = np.asarray(wall_rgb, np.float32) * float(rng.uniform(0.6, 0.8))
    return img, a
