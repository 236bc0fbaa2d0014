"""Stage 0: the passes to evaluate on (synthetic world, an existing world, or RSM).

:func:`prepare_world` makes or finds a folder of passes; :func:`list_passes`
reads what the protocol needs from each pass (route, id, device profile,
frame count, corridor length) into :class:`PassInfo` records.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

from edge.errors import EvaluationError

#: Synthetic-world scales accepted by ``--synthetic``.
SYNTHETIC_SCALES = ("mini", "paper")


@dataclass(frozen=True)
class PassInfo:
    """What the evaluation needs to know about one pass.

    ``length_m`` is the largest ground-truth position of the pass, metres;
    ``fingerprint`` the first 16 hex digits of its content fingerprint
    (:func:`edge.passes.pass_fingerprint`: identity, creation time, frame
    times and CRCs, ground truth), which keys the cache instead of the
    pass's location, so a moved or copied folder keeps its cache, and a
    synthetic world rendered again into the same frames finds it too.
    """

    route: str
    pass_id: str
    device: str
    path: str
    n_frames: int
    length_m: float
    fingerprint: str = ""

    def to_dict(self) -> dict:
        return asdict(self)


def prepare_world(
    out: Path,
    synthetic: str | None = None,
    world: Path | None = None,
    rsm: Path | None = None,
    seed: int = 0,
    corridors: int = 6,
    jobs: int = 1,
) -> Path:
    """The folder of passes to evaluate: exactly one of the three sources.

    ``synthetic``: generate the ``mini`` or ``paper`` synthetic world of
    ``corridors`` corridors (routes ``C1``..) into ``out/world`` with ``jobs``
    processes (complete passes made with the same parameters are reused; a
    world made with other parameters is replaced); ``world``: an
    existing folder of passes; ``rsm``: an RSM-layout dataset, imported once
    into ``out/rsm-passes`` with :mod:`edge.importers`.
    """
    given = [x is not None for x in (synthetic, world, rsm)]
    if sum(given) != 1:
        raise EvaluationError(
            "give exactly one data source: --synthetic mini|paper, --world DIR or --rsm DIR"
        )
    if world is not None:
        world = Path(world)
        if not world.is_dir():
            raise EvaluationError(f"world folder {world} does not exist; give a folder of passes")
        return world
    if rsm is not None:
        return _import_rsm(Path(rsm), Path(out) / "rsm-passes")
    if synthetic not in SYNTHETIC_SCALES:
        raise EvaluationError(
            f"unknown synthetic scale {synthetic!r}; choose one of {', '.join(SYNTHETIC_SCALES)}"
        )
    target = Path(out) / "world"
    from edge import synth

    synth.generate(target, corridors=corridors, seed=seed, scale=synthetic, jobs=jobs,
                   overwrite=True)
    return target


def _import_rsm(src: Path, target: Path) -> Path:
    if not src.is_dir():
        raise EvaluationError(f"RSM folder {src} does not exist; give the dataset's root folder")
    done = target / ".edge-evaluate-complete"
    if done.is_file():
        return target
    try:
        from edge.importers import rsm as rsm_importer
    except ImportError as exc:
        raise EvaluationError(
            f"the RSM importer is not available in this build ({exc}); import the dataset "
            "with `edge import` and pass the folder of passes with --world"
        ) from exc
    from edge.atomic import write_text

    rsm_importer.import_rsm(src, target)
    write_text(done, f"{src}\n")
    return target


def _warn(message: str) -> None:
    import sys

    print(f"edge: warning: {message}", file=sys.stderr, flush=True)


def list_passes(world: Path, routes: list[str] | None = None, warn=_warn) -> list[PassInfo]:
    """Complete passes under ``world`` (optionally only ``routes``), sorted by route then id.

    An incomplete pass (a recording that was cut off and not yet recovered)
    is left out with a warning through ``warn`` naming it and the command
    that finishes it; so is a pass without ground-truth positions.
    """
    from edge.passes import find_passes, open_pass, pass_fingerprint

    found = []
    present: set[str] = set()
    for path in find_passes(Path(world).resolve()):
        p = open_pass(path)
        if not p.complete:
            warn(f"pass {path} is incomplete (its recording did not finish) and is left out of "
                 f"the evaluation; finish it with 'edge pass recover {path}' and run again")
            continue
        meta = p.meta
        route = str(meta.get("route") or "")
        if not route:
            raise EvaluationError(f"pass {path} has no route in its meta; set it with edge pass")
        present.add(route)
        if routes and route not in routes:
            continue
        pos = p.positions()
        if len(pos) == 0:
            warn(f"pass {path} has no ground-truth positions and is left out of the evaluation; "
                 f"check it with 'edge pass validate {path}'")
            continue
        fingerprint = pass_fingerprint(p)[:16]
        found.append(
            PassInfo(
                route=route,
                pass_id=str(meta.get("pass_id") or Path(path).stem),
                device=str(meta.get("device_profile") or "unknown"),
                path=str(path),
                n_frames=len(pos),
                length_m=float(max(pos)),
                fingerprint=fingerprint,
            )
        )
    if routes:
        missing = sorted(set(routes) - {p.route for p in found})
        if missing:
            raise EvaluationError(
                f"route(s) {', '.join(missing)} have no complete pass under {world}; "
                f"routes present: {', '.join(sorted(present)) or 'none'}"
            )
    if not found:
        raise EvaluationError(f"no complete passes under {world}; record, import or generate some")
    return sorted(found, key=lambda p: (p.route, p.pass_id))
