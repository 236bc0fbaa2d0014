"""The synthetic corridor world: a building of corridors, and passes walked through it.

Deterministic from a seed.  A building of corridors (by default six, with
the RSM corridors' lengths) with a repeated door model, notice boards,
posters, signs, room plates, fire extinguishers, windows, pillars,
fire-door portals, ceiling lights and textured floors and walls; passes walked with a hand-held or a head-worn
camera profile under changing conditions (day, night, lights off, people,
moved objects), rendered by a vectorised ray caster and recorded through
the same loop as real recordings (:func:`edge.capture.loop.record`) with a
synthetic camera and a simulated surveyor's wheel.

>>> from edge.synth import generate                          # doctest: +SKIP
>>> paths = generate("work/site", corridors=6, passes=10, seed=0, scale="mini")  # doctest: +SKIP

Scales: ``mini`` (208x117, every 10th camera frame: about 7,600 frames, one
per 0.5 m) and ``paper`` (every frame: about 76,000 frames; the RSM dataset
has 90,302).  ``size=(1280, 720)`` renders at full resolution.

Modules: :mod:`~edge.synth.world` (layout and per-pass conditions),
:mod:`~edge.synth.textures`, :mod:`~edge.synth.lighting`,
:mod:`~edge.synth.scene` (lit atlases and sprites), :mod:`~edge.synth.render`
(the ray caster), :mod:`~edge.synth.motion` (walking), :mod:`~edge.synth.profiles`
(devices, camera response), :mod:`~edge.synth.camera`, :mod:`~edge.synth.wheel`,
:mod:`~edge.synth.site`, :mod:`~edge.synth.sheet`, and :mod:`~edge.synth.devices` (the
synthetic backend of ``edge record``: a pass of this world as recording devices).
"""

from __future__ import annotations


def generate(out, corridors: int = 6, passes: int = 10, seed: int = 0, scale: str = "mini", **kw):
    """Write a synthetic site; see :func:`edge.synth.site.generate`."""
    from edge.synth.site import generate as _generate

    return _generate(out, corridors, passes, seed, scale, **kw)


def true_positions(pass_path):
    """Simulated true positions of a synthetic pass; see :func:`edge.synth.site.true_positions`."""
    from edge.synth.site import true_positions as _tp

    return _tp(pass_path)


def preview(out, **kw):
    """Contact sheet of a generated site; see :func:`edge.synth.sheet.preview`."""
    from edge.synth.sheet import preview as _preview

    return _preview(out, **kw)


__all__ = ["generate", "preview", "true_positions"]
