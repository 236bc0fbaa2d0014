"""Generate a synthetic site: corridors, and passes recorded through the real recording loop.

Layout written by :func:`generate`::

    out/site.json                        parameters, corridors, pass list
    out/passes/C<c>/C<c>_P<pp>.pass      one pass each (edge.passes format)
    out/passes/C<c>/C<c>_P<pp>.pass/true_positions.npy
                                         (N,) float64: the simulated true position (m)
                                         of every frame; meta ``true_positions_file``

Each pass is recorded by :func:`edge.capture.loop.record` from a
:class:`~edge.synth.camera.SyntheticCamera` and a
:class:`~edge.synth.wheel.SimulatedWheel` sharing a
:class:`~edge.hardware.clock.ManualClock`; its ground truth is therefore
derived from the wheel log by the pass writer, exactly as for a real
recording.  Everything is deterministic from ``seed``: the same arguments
give identical frames whatever ``jobs`` is.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from edge import __version__
from edge.atomic import write_text
from edge.capture.truth import TRUE_POSITIONS
from edge.errors import ConfigError
from edge.routes import pass_name, route_name

#: Named scales: image size and the stride of kept camera frames.
SCALES = {"mini": {"size": (208, 117), "stride": 10}, "paper": {"size": (208, 117), "stride": 1}}
#: Tag of a pass's random stream (:func:`pass_seed`).
PASS_STREAM = 15485863
#: Spread of the wheel's scale error from pass to pass around the site's wheel's own.
PASS_SCALE_SD = 0.007
_EPOCH = datetime(2026, 3, 2, tzinfo=UTC).timestamp()


@dataclass(frozen=True)
class PassJob:
    """Everything a worker needs to record one pass."""

    path: str
    corridor: int
    length: float
    pass_index: int
    profile: str
    seed: int
    width: int
    height: int
    stride: int
    site: str
    lighting: str | None = None


def pass_id(corridor: int, pass_index: int) -> str:
    """``C<c>_P<pp>`` for 0-based ``corridor`` and ``pass_index`` (:func:`edge.routes.pass_name`)."""
    return pass_name(corridor + 1, pass_index + 1)


def profile_for(pass_index: int, passes: int) -> str:
    """The first half of a corridor's passes (rounded up) are ``handheld``, the rest ``headworn``."""
    return "handheld" if pass_index < (passes + 1) // 2 else "headworn"


def _check_int(name: str, value, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not lo <= value <= hi:
        raise ConfigError(f"{name}={value!r}: expected an integer from {lo} to {hi}")
    return int(value)


def resolve(corridors, passes, seed, scale, size, stride, lengths, lighting=None) -> dict:
    """Validate the arguments of :func:`generate`; return the site's parameters."""
    from edge.synth.world import RSM_LENGTHS

    corridors = _check_int("corridors", corridors, 1, 99)
    passes = _check_int("passes", passes, 1, 99)
    seed = _check_int("seed", seed, 0, 2**31 - 1)
    if scale not in SCALES:
        raise ConfigError(f"scale={scale!r}: expected one of {', '.join(SCALES)}")
    w, h = SCALES[scale]["size"] if size is None else size
    if isinstance(w, bool) or not isinstance(w, int) or not isinstance(h, int) or not (16 <= w <= 4096 and 9 <= h <= 4096):
        raise ConfigError(f"size={size!r}: expected (width, height) integers from 16x9 to 4096x4096")
    stride = SCALES[scale]["stride"] if stride is None else _check_int("stride", stride, 1, 1000)
    if lengths is None:
        rng = np.random.default_rng([seed, 3])
        lengths = [RSM_LENGTHS[i] if i < len(RSM_LENGTHS) else round(float(rng.uniform(30, 60)), 1)
                   for i in range(corridors)]
    lengths = [float(x) for x in lengths]
    if len(lengths) != corridors:
        raise ConfigError(f"lengths: {len(lengths)} given for {corridors} corridors; give one per corridor")
    for i, x in enumerate(lengths):
        if not (np.isfinite(x) and 3.0 <= x <= 500.0):
            raise ConfigError(f"length of corridor {route_name(i + 1)} = {x!r} m: expected 3 to 500 metres")
    params = {"corridors": corridors, "passes": passes, "seed": seed, "scale": scale,
              "width": int(w), "height": int(h), "stride": int(stride), "lengths": lengths}
    if lighting is not None:
        from edge.synth.world import LIGHTINGS

        lighting = [str(x) for x in lighting]
        if len(lighting) != passes or any(x not in LIGHTINGS for x in lighting):
            raise ConfigError(f"lighting {lighting!r}: give one of {', '.join(LIGHTINGS)} for "
                              f"each of the {passes} passes of a corridor")
        params["lighting"] = lighting
    return params


@dataclass
class PassSetup:
    """The pieces of one synthetic pass before recording (see :func:`pass_setup`)."""

    spec: object  # edge.synth.world.CorridorSpec
    profile: object  # edge.synth.profiles.DeviceProfile
    trajectory: object  # edge.synth.motion.Trajectory
    conditions: object  # edge.synth.world.PassConditions
    scene: object  # edge.synth.scene.Scene
    fps: float  # sensor frame rate
    captures: np.ndarray  # sensor capture times, s (pass time)
    t0: float  # monotonic time of pass time 0
    wall0: float  # wall-clock time of pass time 0
    scale_error: float  # the wheel's in this pass: the site wheel's error + N(0, PASS_SCALE_SD), within +-5 %
    rng: np.random.Generator  # continues into the camera's sensor noise


def pass_seed(seed: int, corridor: int, pass_index: int) -> np.random.SeedSequence:
    """The random stream of one pass (walk, frame times, clock, wheel error, sensor noise).

    Tagged :data:`PASS_STREAM`, apart from the corridor's layout
    (:func:`edge.synth.world.layout_seed`) and conditions; ``corridor`` and
    ``pass_index`` 0-based.
    """
    return np.random.SeedSequence([seed, PASS_STREAM, corridor, pass_index])


def pass_setup(corridor: int, length: float, pass_index: int, profile: str, seed: int,
               lighting: str | None = None) -> PassSetup:
    """Corridor, walk, conditions, scene and timing of pass ``pass_index`` (0-based) of ``corridor``.

    Exactly what :func:`record_pass` records, so other tools (live demos,
    the recorder's synthetic backend :mod:`edge.synth.devices`) replay the same
    pass.  ``rng`` is the pass's own stream (:func:`pass_seed`), never the
    corridor layout's.  ``lighting`` replaces the schedule's
    (:func:`edge.synth.world.pass_conditions`).
    """
    from edge.synth.motion import frame_times, walk
    from edge.synth.profiles import PROFILES
    from edge.synth.scene import build_scene
    from edge.synth.wheel import MAX_SCALE_ERROR
    from edge.synth.world import build_corridor, pass_conditions

    prof = PROFILES[profile]
    rng = np.random.default_rng(pass_seed(seed, corridor, pass_index))
    spec = build_corridor(corridor, length, seed)
    traj = walk(spec.length, prof, rng)
    cond = pass_conditions(spec, pass_index, seed, traj.duration, traj.position, lighting)
    scene = build_scene(spec, cond)
    fps = float(rng.uniform(*prof.fps))
    captures = frame_times(traj.duration, fps, rng)
    day = cond.lighting.startswith("day")
    hour = rng.uniform(9.5, 16.5) if day else rng.uniform(19.5, 23.0)
    t0 = float(1000.0 + rng.uniform(0, 5e5))
    wall0 = _EPOCH + 86400 * (7 * corridor + pass_index) + 3600 * hour
    # One wheel surveys the whole site: its calibration error is shared by every
    # pass, and each pass adds a little of its own (slip, the line walked).
    site_error = float(np.random.default_rng([seed, 7727]).uniform(-0.8, 0.8) * MAX_SCALE_ERROR)
    scale_error = float(np.clip(site_error + rng.normal(0.0, PASS_SCALE_SD), -MAX_SCALE_ERROR, MAX_SCALE_ERROR))
    return PassSetup(spec, prof, traj, cond, scene, fps, captures, t0, wall0, scale_error, rng)


def synthetic_meta(su: PassSetup, seed: int, scale_error: float) -> dict:
    """The pass meta's ``synthetic`` entry: the conditions of the pass ``su`` (wheel error ``scale_error``)."""
    cond, traj = su.conditions, su.trajectory
    return {
        "seed": seed, "lighting": cond.lighting, "wheel_scale_error": scale_error,
        "lights_off": int(len(cond.lights_on) - sum(cond.lights_on)),
        "open_doors": len(cond.open_doors), "people": len(cond.people),
        "props": len(cond.props), "route_length_m": su.spec.length,
        "camera_height_m": float(np.mean(traj.y)), "lateral_offset_m": float(np.mean(traj.x)),
        "hfov_deg": su.profile.hfov_deg,
    }


def record_pass(job: PassJob) -> tuple[str, int]:
    """Record one synthetic pass (run in a worker process); returns ``(path, frames)``."""
    import cv2

    from edge.capture.loop import record
    from edge.capture.truth import save_true_positions
    from edge.hardware.clock import ManualClock
    from edge.passes import PassWriter
    from edge.synth.camera import SyntheticCamera
    from edge.synth.wheel import SimulatedWheel

    cv2.setNumThreads(1)
    su = pass_setup(job.corridor, job.length, job.pass_index, job.profile, job.seed,
                    job.lighting)
    spec, profile, traj, fps, t0 = su.spec, su.profile, su.trajectory, su.fps, su.t0
    scale_error = su.scale_error
    clock = ManualClock(start=t0, wall_offset=su.wall0 - t0)
    wheel = SimulatedWheel(traj.t, traj.z, clock, t0, scale_error)
    camera = SyntheticCamera(su.scene, traj, profile, clock, job.width, job.height, fps, su.captures,
                             job.stride, su.rng, t0=t0)
    path = Path(job.path)
    if path.exists():
        shutil.rmtree(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with camera:
        info = camera.open()
        meta = {
            "site": job.site, "route": spec.route, "pass_id": path.stem,
            "device_profile": profile.name, "width": info.width, "height": info.height,
            "fps": info.fps, "intrinsics": info.intrinsics, "metres_per_tick": wheel.metres_per_tick,
            "camera_backend": "synthetic", "sensor_fps": fps, "frame_stride": job.stride,
            "synthetic": synthetic_meta(su, job.seed, scale_error),
        }
        with PassWriter(path, meta, durable=False, commit_frames=50, commit_interval=5.0,
                        created_wall=su.wall0) as writer:
            with wheel:
                record(camera, wheel, writer, clock)
            save_true_positions(path, writer, camera.true_positions)
    return str(path), len(camera.true_positions)


def true_positions(pass_path) -> np.ndarray:
    """The simulated true position (m along the route) of every frame of a synthetic pass, ``(N,)``."""
    from edge.errors import PassError

    f = Path(pass_path) / TRUE_POSITIONS
    if not f.is_file():
        raise PassError(f"{pass_path}: no {TRUE_POSITIONS}; it is not a pass made by edge synth")
    return np.load(f)


def generator_fingerprint() -> str:
    """sha256 (first 16 hex digits) of the world generator's sources, ``edge/synth/*.py``.

    Stored with a site's parameters, so a site made by an older generator is
    never silently reused as if it were what the current code renders.
    """
    import hashlib

    digest = hashlib.sha256()
    for source in sorted(Path(__file__).resolve().parent.glob("*.py")):
        digest.update(source.name.encode())
        digest.update(source.read_bytes())
    return digest.hexdigest()[:16]


def _is_complete(path: Path) -> bool:
    from edge.passes import open_pass

    if not (path / TRUE_POSITIONS).is_file():
        return False
    try:
        with open_pass(path) as p:
            return bool(p.complete)
    except Exception:
        return False


def planned_passes(corridors: int = 6, passes: int = 10, seed: int = 0, scale: str = "mini", *,
                   stride: int | None = None, lengths=None, lighting=None) -> list[dict]:
    """The passes :func:`generate` would write, without rendering them.

    One dict per pass, in route then pass order: ``route``, ``pass_id``,
    ``device_profile``, ``n_frames`` (the frames it will hold: the walk's
    camera captures, every ``stride``-th) and ``length_m``; what a cost
    projection needs (``edge evaluate --plan``).  About a second per pass.
    """
    params = resolve(corridors, passes, seed, scale, None, stride, lengths, lighting)
    lights = params.get("lighting") or [None] * params["passes"]
    out = []
    for c in range(params["corridors"]):
        for p in range(params["passes"]):
            profile = profile_for(p, params["passes"])
            su = pass_setup(c, params["lengths"][c], p, profile, params["seed"], lights[p])
            out.append({"route": route_name(c + 1), "pass_id": pass_id(c, p),
                        "device_profile": profile,
                        "n_frames": len(su.captures[::params["stride"]]),
                        "length_m": params["lengths"][c]})
    return out


def generate(out, corridors: int = 6, passes: int = 10, seed: int = 0, scale: str = "mini", *,
             jobs: int | None = None, size: tuple[int, int] | None = None, stride: int | None = None,
             lengths=None, overwrite: bool = False, show_progress: bool = True,
             lighting=None) -> list[Path]:
    """Write a synthetic site to ``out``; return the pass directories, sorted.

    Parameters
    ----------
    out : output directory (created).
    corridors, passes : number of corridors (routes ``C1``..) and passes per corridor.
    seed : everything follows from it.
    scale : ``"mini"`` (208x117, every 10th camera frame) or ``"paper"`` (208x117, every frame).
    jobs : worker processes (default: all cores); one pass per worker at a time.
    size : ``(width, height)`` overriding the scale's image size (e.g. ``(1280, 720)``).
    stride : keep every ``stride``-th camera frame, overriding the scale's.
    lengths : corridor lengths in metres (default: the RSM corridors', then random 30-60 m).
    lighting : the lighting of each pass index of every corridor (one of
        :data:`edge.synth.world.LIGHTINGS` per pass; default: each session's schedule).
    overwrite : replace a site in ``out`` made with other parameters (otherwise an error).
    show_progress : show a progress line per finished pass.

    Passes already complete in ``out`` (same parameters) are kept, not redone.
    """
    from edge.progress import progress

    params = resolve(corridors, passes, seed, scale, size, stride, lengths, lighting)
    lights = params.get("lighting") or [None] * params["passes"]
    params["generator"] = generator_fingerprint()
    jobs = (os.cpu_count() or 1) if jobs is None else _check_int("jobs", jobs, 1, 256)
    out = Path(out)
    site_file = out / "site.json"
    reuse = False
    if site_file.exists():
        try:
            old = json.loads(site_file.read_text()).get("params")
        except (OSError, ValueError):
            old = None
        if old != params:
            if not overwrite:
                raise ConfigError(
                    f"{out} holds a synthetic site made with other parameters or by another "
                    f"version of the generator ({old}); choose another output directory "
                    "or overwrite it (edge synth --overwrite)"
                )
            if (out / "passes").is_dir():
                shutil.rmtree(out / "passes")
        reuse = old == params
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"output directory {out}: cannot create it ({exc.strerror}); "
                          "choose a writable place") from None
    site = f"synthetic-s{params['seed']}"
    todo, paths, routes = [], [], []
    for c in range(params["corridors"]):
        ids = []
        for p in range(params["passes"]):
            path = out / "passes" / route_name(c + 1) / f"{pass_id(c, p)}.pass"
            paths.append(path)
            ids.append(pass_id(c, p))
            if not (reuse and _is_complete(path)):
                todo.append(PassJob(str(path), c, params["lengths"][c], p, profile_for(p, params["passes"]),
                                    params["seed"], params["width"], params["height"], params["stride"], site,
                                    lights[p]))
        routes.append({"route": route_name(c + 1), "length_m": params["lengths"][c], "passes": ids})
    # Longest first keeps both workers busy to the end.
    todo.sort(key=lambda j: (-j.length, j.corridor, j.pass_index))
    started = time.perf_counter()
    results = _run(todo, min(jobs, max(len(todo), 1)))
    if show_progress:
        results = progress(results, total=len(todo), desc="edge synth", unit="pass")
    frames = sum(n for _, n in results)
    write_text(site_file, json.dumps({
        "site": site, "generator": "edge.synth", "software_version": f"edge {__version__}",
        "params": params, "routes": routes,
        "passes": [str(p.relative_to(out)) for p in paths],
        "last_run": {"passes_made": len(todo), "frames": frames,
                     "seconds": round(time.perf_counter() - started, 2)},
    }, indent=2) + "\n")
    return sorted(paths)


def _run(todo: list[PassJob], jobs: int):
    if jobs <= 1 or len(todo) <= 1:
        for job in todo:
            yield record_pass(job)
        return
    import multiprocessing as mp

    with mp.get_context("spawn").Pool(jobs) as pool:
        yield from pool.imap_unordered(record_pass, todo)
