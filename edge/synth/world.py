"""The layout of the synthetic building: corridors, what hangs on their walls, and what changes.

Coordinates of one corridor (metres): ``x`` across (left wall at ``-width/2``,
right wall at ``+width/2``), ``y`` up (floor at 0, ceiling at ``height``), ``z``
along the route.  The route's start mark is ``z = 0`` and its end mark
``z = length``; the end walls stand ``margin`` metres beyond both marks.  A
position along the route is therefore simply ``z``.

:func:`build_corridor` lays out one corridor from a seed: a repeated door
model every few metres on both walls (deliberately ambiguous), notice boards,
posters, signs, room plates, fire extinguishers, window bands, pillars and
ceiling lights (distinctive or periodic), and movable props (bins, chairs,
boxes).  :func:`pass_conditions` draws what differs between two passes along
the same corridor: daylight or night, lights off, doors left open, props moved
or removed, posters replaced, a cleaning trolley, people crossing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from edge.errors import ConfigError
from edge.routes import route_name

#: Lengths (metres) of the six RSM corridors, C1..C6 (paper, Table 1).
RSM_LENGTHS = (57.9, 31.0, 52.7, 49.3, 54.3, 55.9)

#: Lighting conditions a pass can be recorded under.
LIGHTINGS = ("day", "night", "day_lights_off", "night_lights_off")

#: Lighting of the five passes of a session, shuffled ("?": sometimes with lights off).
LIGHTING_SCHEDULE = ("day", "day", "night", "day?", "night?")

#: Tags of the world's random streams (the second number of their seed sequences).
LAYOUT_STREAM = 7919
CONDITIONS_STREAM = 104729
SESSION_STREAM = 104723

#: Props that stand on the floor against a wall (billboards facing along the corridor).
PROP_KINDS = ("bin", "chair", "boxes", "plant", "cabinet")


@dataclass(frozen=True)
class Item:
    """A flat thing painted on a wall (``side`` -1 left, +1 right) or on an end wall (0).

    ``z0 < z1`` along the route (for end walls: ``x0 < x1`` across), ``y0 < y1``
    up, metres.  ``seed`` fixes its painted content; ``kind`` is one of
    ``door``, ``poster``, ``board``, ``sign``, ``plate``, ``extinguisher``,
    ``window``, ``pillar``, ``exit``, or small clutter: ``socket``, ``switch``,
    ``vent``, ``callpoint``, ``pipe``, ``trunk``, ``sticker``, ``stain``.
    """

    kind: str
    side: int
    z0: float
    z1: float
    y0: float
    y1: float
    seed: int


@dataclass(frozen=True)
class Prop:
    """A movable object standing on the floor: ``kind``, its centre ``x``, ``z``, size in metres."""

    kind: str
    x: float
    z: float
    width: float
    height: float
    seed: int


@dataclass(frozen=True)
class CorridorSpec:
    """Everything static about one corridor (see the module docstring for coordinates)."""

    route: str
    index: int
    seed: int
    length: float
    width: float
    height: float
    margin: float
    wall_rgb: tuple[float, float, float]
    accent_rgb: tuple[float, float, float]
    floor_rgb: tuple[float, float, float]
    floor_style: int
    door_rgb: tuple[float, float, float]
    door_width: float
    light_z: tuple[float, ...]
    light_rgb: tuple[float, float, float]
    pillar_depth: float
    items: tuple[Item, ...]
    props: tuple[Prop, ...]
    end_style: int
    portals: tuple[float, ...] = ()
    zone_rgb: tuple[tuple[float, float, float], ...] = ()

    def zone(self, z: float) -> int:
        """Index of the zone (between fire-door portals) that ``z`` lies in."""
        return int(sum(z >= p for p in self.portals))

    @property
    def z_min(self) -> float:
        """The start end wall's ``z`` (behind the start mark)."""
        return -self.margin

    @property
    def z_max(self) -> float:
        """The far end wall's ``z``."""
        return self.length + self.margin

    def pillars(self, side: int) -> list[tuple[float, float]]:
        """``(z0, z1)`` of the pillars on ``side``, sorted."""
        return sorted((i.z0, i.z1) for i in self.items if i.kind == "pillar" and i.side == side)


@dataclass(frozen=True)
class Person:
    """Someone walking through the scene: at time ``t`` (s, pass-relative) at ``x0 + vx (t - t0)``, ``z0 + vz (t - t0)``."""

    t0: float
    t1: float
    x0: float
    z0: float
    vx: float
    vz: float
    height: float
    seed: int

    def position(self, t: float) -> tuple[float, float]:
        """``(x, z)`` in metres at pass time ``t``."""
        dt = t - self.t0
        return self.x0 + self.vx * dt, self.z0 + self.vz * dt


@dataclass(frozen=True)
class PassConditions:
    """What is different about one pass through a corridor."""

    lighting: str
    lights_on: tuple[bool, ...]
    light_gain: float
    open_doors: frozenset[int]
    replaced: frozenset[int]
    props: tuple[Prop, ...]
    people: tuple[Person, ...] = field(default=())


def _rgb(rng: np.random.Generator, lo: float, hi: float, tint: float = 0.08) -> tuple:
    base = rng.uniform(lo, hi)
    return tuple(float(np.clip(base + rng.uniform(-tint, tint), 0.02, 0.98)) for _ in range(3))


def _free(occupied: list[tuple[float, float]], z0: float, z1: float, gap: float = 0.15) -> bool:
    return all(z1 + gap <= a or z0 - gap >= b for a, b in occupied)


def layout_seed(seed: int, index: int) -> np.random.SeedSequence:
    """The random stream of corridor ``index``'s layout (:func:`build_corridor`), from ``seed``.

    Each random stream of the world has its own tag (:data:`LAYOUT_STREAM`,
    :data:`CONDITIONS_STREAM`, :data:`SESSION_STREAM`, and
    :data:`edge.synth.site.PASS_STREAM` for a pass's walk and sensor noise),
    so no two draw the same numbers.
    """
    return np.random.SeedSequence([seed, LAYOUT_STREAM, index])


@dataclass
class _Walls:
    """The items of a corridor being laid out, and the spans they occupy on each side wall.

    ``occ[side]`` lists ``(z0, z1)`` metres along the route, padded, on the
    left (-1) and right (+1) walls; ``rng`` is the layout's random stream.
    """

    rng: np.random.Generator
    items: list[Item] = field(default_factory=list)
    occ: dict[int, list[tuple[float, float]]] = field(default_factory=lambda: {-1: [], 1: []})

    def add(self, kind, side, z0, z1, y0, y1, pad=0.0, occupy=True) -> None:
        """Hang an item (metres, see :class:`Item`); it occupies ``z0 - pad .. z1 + pad`` on its wall."""
        self.items.append(Item(kind, side, z0, z1, y0, y1, int(self.rng.integers(1 << 31))))
        if side and occupy:
            self.occ[side].append((z0 - pad, z1 + pad))

    def free(self, side: int, z0: float, z1: float, gap: float = 0.15) -> bool:
        """Whether ``z0..z1`` (m) on wall ``side`` keeps ``gap`` metres from every occupied span."""
        return _free(self.occ[side], z0, z1, gap)


@dataclass(frozen=True)
class _Shell:
    """A corridor's size (m), colours (linear RGB 0..1), door width (m) and ceiling lights (``z``, m)."""

    width: float
    height: float
    margin: float
    wall: tuple
    accent: tuple
    floor_rgb: tuple
    door_rgb: tuple
    door_width: float
    lights: tuple[float, ...]
    light_rgb: tuple[float, float, float]


def _shell(rng: np.random.Generator, length: float) -> _Shell:
    """Size, colours and lights of a corridor of ``length`` m: the layout stream's first draws."""
    width = float(rng.uniform(2.0, 2.6))
    height = float(rng.uniform(2.6, 3.0))
    margin = float(rng.uniform(1.0, 2.5))
    wall = _rgb(rng, 0.55, 0.8, 0.1)
    accent = _rgb(rng, 0.15, 0.5, 0.25)
    floor_rgb = _rgb(rng, 0.2, 0.5, 0.12)
    door_rgb = _rgb(rng, 0.25, 0.6, 0.2)
    door_width = float(rng.uniform(0.85, 1.05))
    spacing = float(rng.uniform(2.4, 3.6))
    offset = float(rng.uniform(0.0, spacing))
    lights = tuple(float(z) for z in np.arange(-margin + offset % spacing + 0.4, length + margin - 0.4, spacing))
    light_rgb = (1.0, float(rng.uniform(0.92, 1.0)), float(rng.uniform(0.82, 0.98)))
    return _Shell(width, height, margin, wall, accent, floor_rgb, door_rgb, door_width, lights, light_rgb)


def _pillars_and_windows(walls: _Walls, length: float, height: float) -> float:
    """A colonnade on both walls along part of the corridor (sometimes), window bands on one wall.

    ``length``, ``height`` metres.  Returns the pillars' depth from the wall, m (0: none).
    """
    rng = walls.rng
    pillar_depth = 0.0
    if rng.random() < 0.6:
        pillar_depth = float(rng.uniform(0.12, 0.28))
        pw = float(rng.uniform(0.35, 0.6))
        pitch = float(rng.uniform(5.0, 8.0))
        start = float(rng.uniform(0.0, length * 0.4))
        stop = float(rng.uniform(length * 0.6, length))
        for z in np.arange(start, stop, pitch):
            for side in (-1, 1):
                walls.add("pillar", side, float(z), float(z + pw), 0.0, height, pad=0.05)
    wside = int(rng.choice([-1, 1]))
    for _ in range(int(rng.integers(1, 3))):
        span = float(rng.uniform(4.0, 10.0))
        z0 = float(rng.uniform(0.0, max(length - span, 0.1)))
        pane = float(rng.uniform(1.0, 1.6))
        for z in np.arange(z0, z0 + span - pane, pane + 0.25):
            if walls.free(wside, z, z + pane, 0.1):
                walls.add("window", wside, float(z), float(z + pane), 0.95, min(2.35, height - 0.3))
    return pillar_depth


def _doors(walls: _Walls, length: float, margin: float, door_width: float) -> None:
    """One door model every few metres on both walls, with room plates and the odd exit sign (m)."""
    rng = walls.rng
    door_pitch = float(rng.uniform(3.5, 6.5))
    for side in (-1, 1):
        z = float(rng.uniform(0.3, door_pitch))
        while z + door_width < length + margin * 0.5:
            if walls.free(side, z - 0.08, z + door_width + 0.08):
                walls.add("door", side, z, z + door_width, 0.0, 2.05, pad=0.1)
                if rng.random() < 0.75:  # room number plate beside the door
                    pz = z + door_width + 0.15
                    if walls.free(side, pz, pz + 0.2, 0.02):
                        walls.add("plate", side, pz, pz + 0.2, 1.45, 1.6)
                if rng.random() < 0.15:
                    walls.add("exit", side, z + door_width / 2 - 0.2, z + door_width / 2 + 0.2, 2.12, 2.3)
            z += door_pitch + float(rng.normal(0.0, 0.25))


def _notices(walls: _Walls, length: float) -> None:
    """Fire extinguishers (with signs) every 12-20 m on alternating walls; boards and posters in free spans."""
    rng = walls.rng
    z = float(rng.uniform(2.0, 10.0))
    side = int(rng.choice([-1, 1]))
    while z < length - 0.5:
        if walls.free(side, z, z + 0.3):
            walls.add("extinguisher", side, z, z + 0.3, 0.25, 0.85, pad=0.05)
            walls.add("sign", side, z, z + 0.3, 1.05, 1.35)
        z += float(rng.uniform(12.0, 20.0))
        side = -side
    for side in (-1, 1):
        z = 0.0
        while z < length:
            kind = "board" if rng.random() < 0.35 else "poster"
            w = float(rng.uniform(0.9, 1.6)) if kind == "board" else float(rng.uniform(0.45, 0.8))
            h = float(rng.uniform(0.7, 1.0)) if kind == "board" else w * float(rng.uniform(1.2, 1.5))
            y0 = float(rng.uniform(1.0, 1.25))
            if rng.random() < 0.7 and walls.free(side, z, z + w):
                walls.add(kind, side, z, z + w, y0, y0 + h, pad=0.05)
                z += w
            z += float(rng.uniform(0.3, 1.5))


def _clutter(walls: _Walls, length: float, margin: float, height: float) -> None:
    """Small clutter everywhere but on doors, windows and pillars (m).

    Sockets, switches, vents, call points, pipes, trunking, stickers, stains:
    each at its own place, so it tells places apart at the scale of patches.
    Clutter occupies no wall span (notices may hang over it).
    """
    rng = walls.rng
    blocking = [(i.z0, i.z1) for i in walls.items if i.kind in ("door", "window", "pillar")]
    sizes = {"socket": (0.09, 0.09, 0.25, 0.4), "switch": (0.08, 0.08, 1.05, 1.25),
             "vent": (0.3, 0.18, 2.0, 2.4), "callpoint": (0.1, 0.1, 1.3, 1.5),
             "pipe": (0.06, height, 0.0, 0.0), "trunk": (1.5, 0.06, 2.2, 2.45),
             "sticker": (0.12, 0.15, 0.9, 1.7), "stain": (0.6, 0.5, 0.1, 1.8)}
    for side in (-1, 1):
        z = float(rng.uniform(0.0, 0.8))
        while z < length + margin * 0.5:
            kind = str(rng.choice(list(sizes), p=[0.2, 0.15, 0.1, 0.05, 0.08, 0.12, 0.15, 0.15]))
            w, h, ylo, yhi = sizes[kind]
            w *= float(rng.uniform(0.8, 1.6)) if kind in ("trunk", "stain") else 1.0
            y0 = 0.0 if kind == "pipe" else float(rng.uniform(ylo, max(ylo, yhi - h)))
            if _free(blocking, z, z + w, 0.05):
                walls.add(kind, side, z, z + w, y0, min(y0 + h, height), occupy=False)
            z += float(rng.exponential(0.9)) + w


def _portals(walls: _Walls, length: float, accent: tuple) -> tuple[tuple[float, ...], tuple]:
    """Fire-door portals across the corridor, one per 20-30 m, and the colour of each zone between them.

    Returns ``(portals, zone_rgb)``: portal ``z`` (m, sorted) at the nearest
    spot clear on both walls, and ``len(portals) + 1`` accent colours (the
    first zone keeps ``accent``).
    """
    rng = walls.rng
    portals = []
    if length > 20:
        for k in range(int(length // 25)):
            zp = (k + 1) * length / (int(length // 25) + 1) + float(rng.normal(0, 1.0))
            for dz in np.arange(0.0, 4.0, 0.1):  # the nearest spot clear on both walls
                spot = next((zp + sg * dz for sg in (1, -1)
                             if all(walls.free(w, zp + sg * dz - 0.2, zp + sg * dz + 0.2, 0.0) for w in (-1, 1))),
                            None)
                if spot is not None:
                    portals.append(round(float(spot), 3))
                    break
    zone_rgb = tuple(accent if k == 0 or rng.random() < 0.4 else _rgb(rng, 0.15, 0.55, 0.25)
                     for k in range(len(portals) + 1))
    return tuple(portals), zone_rgb


def _props(rng: np.random.Generator, length: float, width: float, pillar_depth: float) -> tuple[Prop, ...]:
    """3 to 6 movable props standing against the walls (clear of pillars), ``z`` within the route (m)."""
    props = []
    hw = width / 2
    for _ in range(int(rng.integers(3, 7))):
        kind = str(rng.choice(PROP_KINDS))
        wdt, hgt = {"bin": (0.4, 0.65), "chair": (0.5, 0.9), "boxes": (0.6, 0.7),
                    "plant": (0.5, 1.2), "cabinet": (0.8, 1.3)}[kind]
        s = int(rng.choice([-1, 1]))
        x = s * (hw - pillar_depth - wdt / 2 - 0.05)
        props.append(Prop(kind, float(x), float(rng.uniform(1.0, length - 1.0)), wdt, hgt,
                          int(rng.integers(1 << 31))))
    return tuple(props)


def build_corridor(index: int, length: float, seed: int) -> CorridorSpec:
    """Lay out corridor ``C<index+1>`` (``index`` 0-based) of ``length`` metres, deterministically from ``seed``.

    The stages draw from one random stream (:func:`layout_seed`) in a fixed
    order: the shell (size, colours, lights), pillars and windows, doors,
    extinguishers and notices, clutter, fire-door portals, props, then the
    floor and end-wall styles.  Raises nothing: ``length`` is validated by
    the caller (:func:`edge.synth.site.generate`).
    """
    rng = np.random.default_rng(layout_seed(seed, index))
    sh = _shell(rng, length)
    walls = _Walls(rng)
    pillar_depth = _pillars_and_windows(walls, length, sh.height)
    _doors(walls, length, sh.margin, sh.door_width)
    _notices(walls, length)
    _clutter(walls, length, sh.margin, sh.height)
    portals, zone_rgb = _portals(walls, length, sh.accent)
    props = _props(rng, length, sh.width, pillar_depth)
    return CorridorSpec(
        route=route_name(index + 1), index=index, seed=seed, length=float(length), width=sh.width,
        height=sh.height, margin=sh.margin, wall_rgb=sh.wall, accent_rgb=sh.accent, floor_rgb=sh.floor_rgb,
        floor_style=int(rng.integers(3)), door_rgb=sh.door_rgb, door_width=sh.door_width,
        light_z=sh.lights, light_rgb=sh.light_rgb, pillar_depth=pillar_depth, items=tuple(walls.items),
        props=props, end_style=int(rng.integers(3)), portals=portals,
        zone_rgb=zone_rgb,
    )


def pass_conditions(spec: CorridorSpec, pass_index: int, seed: int, duration: float,
                    z_of_t, lighting: str | None = None) -> PassConditions:
    """Draw the conditions of pass ``pass_index`` (0-based) through ``spec``.

    Lighting follows :data:`LIGHTING_SCHEDULE` within each session of five
    passes (``pass_index // 5``), so every session has daylight and night passes.

    ``duration`` is the pass's length in seconds and ``z_of_t`` maps pass time
    (s) to the walker's position (m), so people cross where the camera sees them.
    ``lighting`` (one of :data:`LIGHTINGS`) replaces the schedule's; everything
    else is drawn as without it.
    """
    rng = np.random.default_rng(np.random.SeedSequence([seed, CONDITIONS_STREAM, spec.index, pass_index]))
    # Passes come in sessions of five (one device each, as in RSM); each session
    # has two or three daylight passes and one or two at night, in shuffled order.
    session = np.random.default_rng(np.random.SeedSequence([seed, SESSION_STREAM, spec.index, pass_index // 5]))
    slot = LIGHTING_SCHEDULE[int(session.permutation(5)[pass_index % 5])]
    r = rng.random()
    drawn = {"day": "day", "night": "night", "day?": "day_lights_off" if r < 0.5 else "day",
             "night?": "night_lights_off" if r < 0.6 else "night"}[slot]
    if lighting is None:
        lighting = drawn
    else:
        if lighting not in LIGHTINGS:
            raise ConfigError(f"lighting {lighting!r}: expected one of {', '.join(LIGHTINGS)}")
        lighting = str(lighting)
    n = len(spec.light_z)
    on = np.ones(n, bool)
    if lighting.endswith("lights_off"):
        if rng.random() < 0.5:  # a section of the corridor is dark
            a = int(rng.integers(0, max(n - 3, 1)))
            on[a:a + int(rng.integers(3, max(4, n // 2)))] = False
        else:  # every other light
            on[int(rng.integers(2))::2] = False
    on &= rng.random(n) > 0.04  # the odd broken tube
    doors = [i for i, it in enumerate(spec.items) if it.kind == "door"]
    open_doors = frozenset(i for i in doors if rng.random() < 0.12)
    posters = [i for i, it in enumerate(spec.items) if it.kind in ("poster", "board")]
    replaced = frozenset(i for i in posters if rng.random() < 0.06)
    props = []
    for p in spec.props:
        r = rng.random()
        if r < 0.15:
            continue  # taken away
        if r < 0.4:
            p = Prop(p.kind, p.x, float(np.clip(p.z + rng.normal(0, 1.2), 0.3, spec.length)),
                     p.width, p.height, p.seed)
        props.append(p)
    if rng.random() < 0.25:  # a cleaning obstruction in the middle of the corridor
        kind = str(rng.choice(["trolley", "wetfloor"]))
        props.append(Prop(kind, float(rng.uniform(-0.5, 0.5)) * spec.width / 2,
                          float(rng.uniform(3.0, max(spec.length - 3.0, 3.5))),
                          0.7 if kind == "trolley" else 0.35, 1.0 if kind == "trolley" else 0.6,
                          int(rng.integers(1 << 31))))
    people = []
    hw = spec.width / 2
    for _ in range(int(rng.poisson(1.2))):
        t_see = float(rng.uniform(0.1, 0.9)) * duration
        z_cam = float(z_of_t(t_see))
        speed = float(rng.uniform(0.9, 1.5))
        if rng.random() < 0.5:  # crosses the corridor a few metres ahead
            zc = z_cam + float(rng.uniform(2.5, 8.0))
            s = int(rng.choice([-1, 1]))
            people.append(Person(t_see, t_see + 2 * hw / speed, -s * hw, zc, s * speed, 0.0,
                                 float(rng.uniform(1.55, 1.9)), int(rng.integers(1 << 31))))
        else:  # walks towards the camera along one side
            z0 = z_cam + float(rng.uniform(8.0, 15.0))
            x = float(rng.choice([-1, 1])) * (hw - 0.45)
            people.append(Person(t_see, t_see + 20.0, x, z0, 0.0, -speed,
                                 float(rng.uniform(1.55, 1.9)), int(rng.integers(1 << 31))))
    return PassConditions(lighting, tuple(bool(b) for b in on), float(rng.uniform(0.85, 1.15)),
                          open_doors, replaced, tuple(props), tuple(people))
