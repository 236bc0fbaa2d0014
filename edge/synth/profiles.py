"""Device profiles and the camera response: radiance in, ``uint8`` RGB out.

Two profiles after the RSM dataset's devices (paper, Section 3): a hand-held
phone (LG Nexus 4, held at chest height) and a head-worn camera (Google
Glass, at eye level, wider field of view, cooler and noisier, more motion
blur, brighter exposure).  They differ in every stage of the response:

1. optics: Gaussian blur ``blur_px`` (pixels of a 1280-wide image, scaled
   with the image), combined with a 0.45 px anti-aliasing blur of the
   rendered pixels, and motion blur along the image motion during ``exposure_s``;
2. vignetting ``vignette`` (relative fall-off at the corners);
3. auto exposure: a gain that steers mean luminance to ``target`` with time
   constant ``ae_tau_s``, biased by ``ev_bias`` stops, limited to ``max_gain``;
4. colour: a 3x3 matrix ``colour`` (white balance, saturation) on linear RGB;
5. sensor noise: Gaussian, ``noise`` (in 8-bit steps at unit gain) growing
   with the gain to the power 0.4;
6. tone curve: soft highlight shoulder, then gamma ``1/gamma``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DeviceProfile:
    """A camera carried in one way (see the module docstring for each field's stage)."""

    name: str
    hfov_deg: float
    height_m: tuple[float, float]  # camera height range over passes, metres
    pitch_deg: float  # mean pitch (negative: looking down)
    fps: tuple[float, float]  # camera frame-rate range over passes
    bob_m: float  # vertical gait bob amplitude at 1.3 m/s
    sway_m: float  # lateral gait sway amplitude
    yaw_deg: float  # heading wobble amplitude (gait + looking around)
    tremor_deg: float  # hand tremor (fast, small)
    blur_px: float
    exposure_s: float
    vignette: float
    target: float
    ev_bias: float
    ae_tau_s: float
    max_gain: float
    colour: tuple[tuple[float, float, float], ...]
    noise: float
    gamma: float
    shoulder: float


HANDHELD = DeviceProfile(
    name="handheld", hfov_deg=58.0, height_m=(1.15, 1.35), pitch_deg=-4.0, fps=(24.0, 30.0),
    bob_m=0.012, sway_m=0.01, yaw_deg=1.5, tremor_deg=0.35, blur_px=1.0, exposure_s=1 / 60,
    vignette=0.12, target=0.30, ev_bias=0.0, ae_tau_s=0.35, max_gain=24.0,
    colour=((1.08, -0.06, -0.02), (-0.04, 1.06, -0.02), (-0.02, -0.08, 0.98)),
    noise=1.6, gamma=2.2, shoulder=1.4,
)

HEADWORN = DeviceProfile(
    name="headworn", hfov_deg=72.0, height_m=(1.58, 1.75), pitch_deg=-1.0, fps=(28.0, 30.0),
    bob_m=0.025, sway_m=0.018, yaw_deg=2.0, tremor_deg=0.1, blur_px=2.0, exposure_s=1 / 30,
    vignette=0.22, target=0.33, ev_bias=0.1, ae_tau_s=0.8, max_gain=12.0,
    colour=((0.9, 0.07, 0.03), (0.04, 0.92, 0.04), (0.03, 0.1, 1.07)),
    noise=2.6, gamma=2.0, shoulder=1.1,
)

PROFILES = {p.name: p for p in (HANDHELD, HEADWORN)}

#: Blur (pixels) standing in for the anti-aliasing the ray caster does not do.
ANTIALIAS_PX = 0.45
#: Resolution and range of the tone-curve table (linear values per step, largest value).
LUT_STEPS = 4096
LUT_MAX = 4.0


class Response:
    """The stateful camera response of one pass (auto exposure remembers the previous frame)."""

    def __init__(self, profile: DeviceProfile, width: int, height: int, rng: np.random.Generator) -> None:
        self.p, self.w, self.h, self.rng = profile, width, height, rng
        yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
        r2 = ((xx - (width - 1) / 2) ** 2 + (yy - (height - 1) / 2) ** 2) / ((width / 2) ** 2 + (height / 2) ** 2)
        self.vig = (1 - profile.vignette * r2)[..., None].astype(np.float32)
        self.M = np.asarray(profile.colour, np.float32).T
        self.gain: float | None = None
        self.last_t: float | None = None
        # Tone curve and gamma as one table over linear values 0..LUT_MAX.
        k = profile.shoulder
        v = np.arange(int(LUT_MAX * LUT_STEPS) + 1, dtype=np.float64) / LUT_STEPS
        tone = np.clip((1 - np.exp(-k * v)) / (1 - np.exp(-k)), 0, 1) ** (1 / profile.gamma)
        self.lut = (tone * 255 + 0.5).astype(np.uint8)

    def __call__(self, radiance: np.ndarray, t: float, motion_px: tuple[float, float]) -> np.ndarray:
        """``(H, W, 3) uint8`` RGB from radiance; ``t`` seconds; ``motion_px`` image motion (dx, dy) during exposure."""
        import cv2

        p = self.p
        img = radiance
        sigma = float(np.hypot(p.blur_px * self.w / 1280.0, ANTIALIAS_PX))
        if sigma > 0.25:
            img = cv2.GaussianBlur(img, (0, 0), sigma)
        mx, my = motion_px
        n = int(round(max(abs(mx), abs(my))))
        if n >= 2:
            k = np.zeros((2 * n + 1, 2 * n + 1), np.float32)
            for i in range(n + 1):
                a = i / n - 0.5
                k[int(round(n + a * my)), int(round(n + a * mx))] = 1
            img = cv2.filter2D(img, -1, k / k.sum())
        img = img * self.vig
        luma = float((img[::4, ::4] @ np.array([0.2126, 0.7152, 0.0722], np.float32)).mean())
        want = p.target / max(luma, 1e-4)
        if self.gain is None:
            self.gain = want
        else:
            a = 1 - np.exp(-(t - self.last_t) / p.ae_tau_s)
            self.gain = float(np.exp((1 - a) * np.log(self.gain) + a * np.log(want)))
        self.gain = float(np.clip(self.gain, 0.05, p.max_gain))
        self.last_t = t
        img = img * np.float32(self.gain * 2 ** p.ev_bias)
        img = img @ self.M
        sd = p.noise / 255 * max(self.gain, 1.0) ** 0.4
        noise = self.rng.standard_normal((self.h, self.w, 1), np.float32) * 0.6
        noise = noise + self.rng.standard_normal((self.h, self.w, 3), np.float32) * 0.8
        img += noise * np.float32(sd)
        np.clip(img, 0, (len(self.lut) - 1) / LUT_STEPS, out=img)
        return self.lut[(img * LUT_STEPS).astype(np.int32)]
