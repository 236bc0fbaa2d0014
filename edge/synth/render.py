"""A vectorised ray caster for a corridor box with pillars and billboard sprites.

The corridor is the box ``|x| <= width/2``, ``0 <= y <= height``,
``z_min <= z <= z_max`` (see :mod:`edge.synth.world`).  Every pixel's ray is
intersected analytically with the six planes; pillars (boxes of one depth
standing against a wall) are handled per wall by one extra plane
``|x| = width/2 - depth`` and a sorted search over the pillars' ``z``
intervals, so their number costs nothing.  Texture lookups are bilinear in
the mip level chosen from each ray's footprint (distance times pixel angle
over the root of the incidence cosine).  Sprites are tested only within the
screen rectangle their corners project to.  All float32.

Camera model: pinhole with square pixels, principal point at the centre.
Pose ``(x, y, z, yaw, pitch, roll)``, metres and radians: yaw turns right
(towards +x), pitch up, roll clockwise as seen by the camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edge.synth.scene import Scene
from edge.synth.textures import TEXEL

#: Pixels cast per block (keeps the temporaries in cache at high resolutions).
CHUNK = 16384


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a ``width x height`` image with horizontal field of view ``hfov_deg``."""

    width: int
    height: int
    hfov_deg: float

    @property
    def f(self) -> float:
        """Focal length in pixels."""
        return self.width / 2 / np.tan(np.radians(self.hfov_deg) / 2)

    def as_dict(self) -> dict:
        """``{"fx", "fy", "cx", "cy", "dist"}`` as :class:`~edge.hardware.base.CameraInfo` reports it."""
        return {"fx": self.f, "fy": self.f, "cx": (self.width - 1) / 2, "cy": (self.height - 1) / 2,
                "dist": [0.0, 0.0, 0.0, 0.0, 0.0]}


def rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """World-from-camera rotation ``(3, 3)``; camera axes: x right, y up, z forward."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    r_yaw = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    r_pitch = np.array([[1, 0, 0], [0, cp, sp], [0, -sp, cp]])
    r_roll = np.array([[cr, sr, 0], [-sr, cr, 0], [0, 0, 1]])
    return (r_yaw @ r_pitch @ r_roll).astype(np.float32)


class Renderer:
    """Renders a :class:`~edge.synth.scene.Scene` to linear radiance images ``(H, W, 3) float32``."""

    def __init__(self, scene: Scene, intr: Intrinsics) -> None:
        self.scene, self.intr = scene, intr
        w, h, f = intr.width, intr.height, intr.f
        u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        rays = np.stack([(u - (w - 1) / 2) / f, -(v - (h - 1) / 2) / f, np.ones_like(u)], -1)
        rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
        self.rays = rays.reshape(-1, 3).astype(np.float32)
        self.pix = np.float32(1.0 / f)
        sp = scene.spec
        self.pillars = {s: np.array(sp.pillars(s), np.float32).reshape(-1, 2) for s in (-1, 1)}
        self.scale = (1.0 / (TEXEL * 2.0 ** np.arange(scene.levels))).astype(np.float32)

    def render(self, pose, t_pass: float = 0.0) -> np.ndarray:
        """Radiance ``(H, W, 3) float32`` seen from ``pose = (x, y, z, yaw, pitch, roll)``.

        ``t_pass`` (seconds since the pass started) places the moving people.
        """
        n = len(self.rays)
        img = np.empty((n, 3), np.float32)
        depth = np.empty(n, np.float32)
        R = None
        for a in range(0, n, CHUNK):  # blocks small enough for the CPU caches
            hit = self.cast(pose, slice(a, a + CHUNK))
            img[a:a + CHUNK] = self._sample(hit["surface"], hit["level"], hit["u"], hit["v"])
            img[a:a + CHUNK] *= hit["shade"][:, None]
            depth[a:a + CHUNK] = hit["t"]
            R = hit["R"]
        if self.scene.sprites:
            x, y, z = (float(p) for p in pose[:3])
            self._sprites(img, depth, (x, y, z), R, t_pass)
        return img.reshape(self.intr.height, self.intr.width, 3)

    def cast(self, pose, pixels: slice = slice(None)) -> dict:
        """Intersect the rays of ``pixels`` (default: all) with the corridor (sprites aside).

        Returns flat ``(n,)`` arrays over the pixels in row-major order: ``t``
        distance along the unit ray (m), ``surface`` index into
        :data:`edge.synth.scene.SURFACES`, ``u``, ``v`` atlas coordinates (m),
        ``level`` mip level, ``shade`` (pillar side faces are darker); plus
        ``d`` ``(n, 3)`` ray directions and ``R`` the camera rotation.
        """
        x, y, z, yaw, pitch, roll = (float(p) for p in pose)
        R = rotation(yaw, pitch, roll)
        d = self.rays[pixels] @ R.T
        dx, dy, dz = d[:, 0].copy(), d[:, 1].copy(), d[:, 2].copy()
        for a in (dx, dy, dz):
            a[np.abs(a) < 1e-6] = 1e-6
        sp = self.scene.spec
        hw = np.float32(sp.width / 2)
        sx = np.where(dx > 0, 1, -1).astype(np.int8)
        t_side = (sx * hw - x) / dx
        u_side = z + t_side * dz  # z of the wall hit
        shade = np.ones_like(dx)
        if sp.pillar_depth > 0:
            t_side, u_side, shade = self._pillars(x, z, dx, dz, sx, hw, t_side, u_side, shade)
        t_fc = np.where(dy > 0, sp.height - y, -y) / dy
        t_end = np.where(dz > 0, sp.z_max - z, sp.z_min - z) / dz
        t = np.minimum(np.minimum(t_side, t_fc), t_end)
        hit_side = t == t_side
        hit_fc = ~hit_side & (t == t_fc)
        hit_end = ~hit_side & ~hit_fc
        px, py, pz = x + t * dx, y + t * dy, z + t * dz
        sid = np.where(hit_side, np.where(sx > 0, 1, 0),
                       np.where(hit_fc, np.where(dy > 0, 3, 2), np.where(dz > 0, 4, 5)))
        u = np.where(hit_side, u_side, np.where(hit_fc, pz, px + hw)) - np.where(hit_end, 0, sp.z_min)
        v = np.where(hit_fc, px + hw, py)
        cosi = np.abs(np.where(hit_side, dx, np.where(hit_fc, dy, dz)))
        foot = t * self.pix / np.sqrt(np.maximum(cosi, 0.05))
        level = np.clip(np.floor(np.log2(np.maximum(foot, 1e-6) / TEXEL) + 0.5), 0, self.scene.levels - 1).astype(np.int32)
        shade = np.where(hit_side, shade, 1).astype(np.float32)
        return {"t": t, "surface": sid, "u": u.astype(np.float32), "v": v.astype(np.float32),
                "level": level, "shade": shade, "d": d, "R": R}

    def _pillars(self, x, z, dx, dz, sx, hw, t_side, u_side, shade):
        sp = self.scene.spec
        inner = hw - np.float32(sp.pillar_depth)
        for s in (-1, 1):
            iv = self.pillars[s]
            if len(iv) == 0:
                continue
            m = np.nonzero(sx == s)[0]
            ddx, ddz = dx[m], dz[m]
            t_in = (s * inner - x) / ddx
            z_in = z + t_in * ddz
            k = np.searchsorted(iv[:, 0], z_in, side="right") - 1
            kc = np.clip(k, 0, len(iv) - 1)
            inside = (k >= 0) & (z_in < iv[kc, 1])
            z_wall = u_side[m]
            fwd = ddz > 0
            j = np.clip(k + 1, 0, len(iv) - 1)
            face_f = fwd & (k + 1 < len(iv)) & (iv[j, 0] < z_wall) & ~inside
            face_b = ~fwd & (k >= 0) & (iv[kc, 1] > z_wall) & ~inside
            z_face = np.where(face_f, iv[j, 0] + 0.01, iv[kc, 1] - 0.01)
            t_face = (z_face - z) / ddz
            tn = np.where(inside, t_in, np.where(face_f | face_b, t_face, t_side[m]))
            un = np.where(inside, z_in, np.where(face_f | face_b, z_face, z_wall))
            shade[m] = np.where(face_f | face_b, 0.7, 1.0)
            t_side[m], u_side[m] = tn, un
        return t_side, u_side, shade

    def _sample(self, sid, level, u, v) -> np.ndarray:
        sc = self.scene
        s = self.scale[level]
        fx, fy = u * s - 0.5, v * s - 0.5
        w, h = sc.wid[sid, level], sc.hgt[sid, level]
        x0, y0 = np.floor(fx), np.floor(fy)
        ax, ay = (fx - x0)[:, None], (fy - y0)[:, None]
        x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
        x1, y1 = np.clip(x0 + 1, 0, w - 1), np.clip(y0 + 1, 0, h - 1)
        x0, y0 = np.clip(x0, 0, w - 1), np.clip(y0, 0, h - 1)
        base = sc.row_off[sid, level] * sc.cols + sc.col_off[sid, level]
        r0, r1 = base + y0 * sc.cols, base + y1 * sc.cols
        a = sc.atlas
        top = np.take(a, r0 + x0, axis=0)
        top += (np.take(a, r0 + x1, axis=0) - top) * ax
        bot = np.take(a, r1 + x0, axis=0)
        bot += (np.take(a, r1 + x1, axis=0) - bot) * ax
        top += (bot - top) * ay
        return top

    def _sprites(self, img, depth, origin, R, t_pass):
        sc, intr = self.scene, self.intr
        x, y, z = origin
        W, H, f = intr.width, intr.height, intr.f
        o = np.array(origin, np.float32)
        for sp in sc.sprites:
            zs, x0, x1, light = sp.z, sp.x0, sp.x1, None
            if sp.person is not None:
                person = sc.cond.people[sp.person]
                if not person.t0 <= t_pass <= person.t1:
                    continue
                px, zs = person.position(t_pass)
                x0, x1 = px - 0.25, px + 0.25
                cell = int(np.clip((zs - sc.spec.z_min) / 0.1, 0, len(sc.person_light) - 1))
                light = sc.person_light[cell]
            dist = zs - z
            if not 0.15 < dist < 40.0 or not sc.spec.z_min < zs < sc.spec.z_max:
                continue
            corners = np.array([[x0, sp.y0, zs], [x1, sp.y0, zs], [x0, sp.y1, zs], [x1, sp.y1, zs]],
                               np.float32) - o
            cam = corners @ R
            if np.any(cam[:, 2] <= 0.05):
                c0, c1, r0, r1 = 0, W, 0, H
            else:
                uu = (W - 1) / 2 + f * cam[:, 0] / cam[:, 2]
                vv = (H - 1) / 2 - f * cam[:, 1] / cam[:, 2]
                c0, c1 = max(int(np.floor(uu.min())), 0), min(int(np.ceil(uu.max())) + 1, W)
                r0, r1 = max(int(np.floor(vv.min())), 0), min(int(np.ceil(vv.max())) + 1, H)
            if c0 >= c1 or r0 >= r1:
                continue
            idx = (np.arange(r0, r1)[:, None] * W + np.arange(c0, c1)[None, :]).ravel()
            dd = self.rays[idx] @ R.T
            ddz = np.where(dd[:, 2] > 1e-6, dd[:, 2], np.float32(1e-6))
            tt = dist / ddz
            hx, hy = x + tt * dd[:, 0], y + tt * dd[:, 1]
            inside = (tt < depth[idx]) & (hx >= x0) & (hx < x1) & (hy >= sp.y0) & (hy < sp.y1)
            if not inside.any():
                continue
            lv = int(np.clip(np.floor(np.log2(max(dist * self.pix / TEXEL, 1e-6)) + 0.5), 0, len(sp.levels) - 1))
            tex = sp.levels[lv]
            th, tw = tex.shape[:2]
            ci = np.clip(((hx - x0) / (x1 - x0) * tw).astype(np.int64), 0, tw - 1)
            ri = np.clip(((sp.y1 - hy) / (sp.y1 - sp.y0) * th).astype(np.int64), 0, th - 1)
            texel = tex[ri, ci]
            m = inside & (texel[:, 3] > 0.5)
            sel = idx[m]
            rgb = texel[m, :3]
            img[sel] = rgb if light is None else rgb * light
            depth[sel] = tt[m]
