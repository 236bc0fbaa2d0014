"""Baked lighting: irradiance on every corridor surface from lights, windows and ambient light.

Ceiling panels are Lambertian emitters facing down; window panes, by day,
are Lambertian emitters facing into the corridor.  Irradiance at a surface
point ``p`` with normal ``n`` from a source at ``l`` with normal ``m`` and
intensity ``I`` is ``I max(m.(p-l), 0) max(n.(l-p), 0) / d^4`` (``d = |p-l|``;
two cosines over ``d^2``).  No shadows; an ambient term, a bounce term on the
ceiling, and corner darkening (ambient occlusion) stand in for the rest.
Computed on a 10 cm grid (``(rows, cols, 3) float32``, linear light) and
upsampled onto the texture atlases by :mod:`edge.synth.scene`.
"""

from __future__ import annotations

import numpy as np

from edge.synth.world import CorridorSpec, PassConditions

#: Lightmap cell size, metres.
CELL = 0.10
DAYLIGHT_RGB = np.array([0.85, 0.93, 1.05], np.float32)
PANEL_INTENSITY = 4.0
WINDOW_RADIANCE = 2.2
REACH = 12.0
BLOCK = 4.0


def sources(spec: CorridorSpec, cond: PassConditions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Light sources as ``(positions (K, 3), normals (K, 3), rgb intensities (K, 3))``."""
    pos, nrm, rgb = [], [], []
    light = np.asarray(spec.light_rgb, np.float32) * PANEL_INTENSITY * cond.light_gain
    for z, on in zip(spec.light_z, cond.lights_on, strict=True):
        if on:
            pos.append((0.0, spec.height - 0.01, z))
            nrm.append((0.0, -1.0, 0.0))
            rgb.append(light)
    if cond.lighting.startswith("day"):
        hw = spec.width / 2
        for it in spec.items:
            if it.kind == "window":
                area = (it.z1 - it.z0) * (it.y1 - it.y0)
                pos.append((it.side * (hw - 0.02), (it.y0 + it.y1) / 2, (it.z0 + it.z1) / 2))
                nrm.append((-it.side, 0.0, 0.0))
                rgb.append(DAYLIGHT_RGB * WINDOW_RADIANCE * area)
    if not pos:
        z = np.zeros((0, 3), np.float32)
        return z, z, z
    return (np.asarray(pos, np.float32), np.asarray(nrm, np.float32), np.asarray(rgb, np.float32))


def irradiance(points: np.ndarray, normal, src, reach: float = REACH) -> np.ndarray:
    """Irradiance ``(P, 3)`` at ``points (P, 3)`` with one shared ``normal`` from ``src`` (see :func:`sources`).

    Sources more than ``reach`` metres away along ``z`` are left out (their
    contribution falls as the fourth power of distance); points are processed
    in blocks of :data:`BLOCK` metres of ``z``.
    """
    pos = src[0]
    out = np.zeros((len(points), 3), np.float32)
    if len(pos) == 0:
        return out
    pz = points[:, 2]
    for z0 in np.arange(float(pz.min()), float(pz.max()) + BLOCK, BLOCK):
        m = (pz >= z0) & (pz < z0 + BLOCK)
        near = np.abs(pos[:, 2] - (z0 + BLOCK / 2)) < reach + BLOCK / 2
        if m.any() and near.any():
            out[m] = _irradiance(points[m], normal, tuple(a[near] for a in src))
    return out


def _irradiance(points: np.ndarray, normal, src) -> np.ndarray:
    pos, nrm, rgb = src
    v = pos[None, :, :] - points[:, None, :]  # point -> light, (P, K, 3)
    d2 = np.maximum((v * v).sum(-1), 0.04)
    cos_s = np.maximum(v @ np.asarray(normal, np.float32), 0)
    cos_l = np.maximum(-(v * nrm[None]).sum(-1), 0)
    w = cos_s * cos_l / (d2 * d2)
    return (w @ rgb).astype(np.float32)


def _grid(n0: float, n1: float) -> np.ndarray:
    return np.arange(n0 + CELL / 2, n1, CELL, dtype=np.float32)


def lightmaps(spec: CorridorSpec, cond: PassConditions) -> dict[str, np.ndarray]:
    """Irradiance maps keyed ``left``, ``right``, ``floor``, ``ceiling``, ``far``, ``near``.

    Wall maps are indexed ``[y, z]``, floor and ceiling ``[x, z]``, end walls
    ``[y, x]``, on the :data:`CELL` grid, rows starting at ``y = 0`` / ``x = -width/2``.
    """
    src = sources(spec, cond)
    hw, h = spec.width / 2, spec.height
    ys, zs, xs = _grid(0, h), _grid(spec.z_min, spec.z_max), _grid(-hw, hw)
    ambient = np.float32(0.05 if cond.lighting.startswith("day") else 0.03)
    out = {}
    for name, side in (("left", -1), ("right", 1)):
        Y, Z = np.meshgrid(ys, zs, indexing="ij")
        pts = np.stack([np.full_like(Y, side * hw), Y, Z], -1).reshape(-1, 3)
        e = irradiance(pts, (-side, 0, 0), src).reshape(len(ys), len(zs), 3)
        ao = (1 - 0.35 * np.exp(-ys / 0.12)) * (1 - 0.3 * np.exp(-(h - ys) / 0.12))
        out[name] = (e + ambient) * ao[:, None, None]
    X, Z = np.meshgrid(xs, zs, indexing="ij")
    pts = np.stack([X, np.zeros_like(X), Z], -1).reshape(-1, 3)
    e = irradiance(pts, (0, 1, 0), src).reshape(len(xs), len(zs), 3)
    ao = 1 - 0.35 * np.exp(-(hw - np.abs(xs)) / 0.12)
    out["floor"] = (e + ambient) * ao[:, None, None]
    bounce = 0.25 * out["floor"].mean(axis=0, keepdims=True)
    halo = np.zeros((len(xs), len(zs), 3), np.float32)
    for z, on in zip(spec.light_z, cond.lights_on, strict=True):
        if on:
            r = np.sqrt(xs[:, None] ** 2 + (zs[None, :] - z) ** 2)
            halo += (0.06 * PANEL_INTENSITY * cond.light_gain * np.exp(-r / 0.6))[..., None]
    ao = 1 - 0.3 * np.exp(-(hw - np.abs(xs)) / 0.12)
    out["ceiling"] = (bounce + halo * np.asarray(spec.light_rgb, np.float32) + ambient) * ao[:, None, None]
    for name, z, nz in (("far", spec.z_max, -1.0), ("near", spec.z_min, 1.0)):
        Y, X = np.meshgrid(ys, xs, indexing="ij")
        pts = np.stack([X, Y, np.full_like(X, z)], -1).reshape(-1, 3)
        e = irradiance(pts, (0, 0, nz), src).reshape(len(ys), len(xs), 3)
        out[name] = e + ambient + 0.3 * bounce.mean()
    return out


def illumination_along(spec: CorridorSpec, maps: dict[str, np.ndarray], z: float) -> np.ndarray:
    """Irradiance ``(3,)`` on an upright object standing at ``z`` (mean of both walls at 1 m)."""
    col = int(np.clip((z - spec.z_min) / CELL, 0, maps["left"].shape[1] - 1))
    row = int(min(1.0 / CELL, maps["left"].shape[0] - 1))
    return 0.5 * (maps["left"][row, col] + maps["right"][row, col]) + 0.3 * maps["floor"][:, col].mean(0)
