"""Grow a site's index from wearers' walks, list what was grown, and take it out again.

``edge site grow WALK... --index site.sqlite --model model.onnx``
(:func:`grow_site`) places each walk against the surveyed passes
(:mod:`edge.site.place`), judges its stretches (:mod:`edge.site.accept`)
and adds every accepted stretch as a pass of the index, with its provenance
(:mod:`edge.index.provenance`).  All stretches of one walk are added in one
transaction: a walk is in the index whole or not at all.  Surveyed passes
are never changed: the grown pass's rows are new rows, and a grown pass
never places another walk.

``edge site status`` (:func:`site_status`) lists what was grown, when and
from what; ``edge site shrink`` (:func:`shrink_site`) deletes grown passes
by date or by id, leaving the index as it was before they were added.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from edge.errors import ConfigError, IndexStoreError, PassError
from edge.index.provenance import GROWN, grown_passes, provenance
from edge.site.accept import AcceptPolicy, Stretch, judge

#: ``meta.source`` of a walk recorded by ``edge localize --record``.
LOCALIZED = "localized"


@dataclass
class WalkResult:
    """What :func:`grow_site` did with one walk.

    ``status``: ``"grown"`` (at least one stretch added), ``"refused"``,
    ``"already grown"`` or ``"would grow"`` (a dry run).  ``added``: the
    index pass_ids written.  ``placement``: the :class:`~edge.site.place.Placement`
    (``None`` when the walk was not placed).
    """

    path: Path
    pass_id: str
    status: str
    stretches: list[Stretch] = field(default_factory=list)
    added: list[str] = field(default_factory=list)
    reason: str = ""
    placement: object = None

    def report(self) -> dict:
        """A JSON-able record of the decision (``--report``)."""
        out = {"walk": str(self.path), "pass_id": self.pass_id, "status": self.status,
               "reason": self.reason, "added": self.added,
               "stretches": [{"first": s.first, "last": s.last, "route": s.route,
                              "accepted": s.accepted, "reason": s.reason, **s.figures}
                             for s in self.stretches]}
        pl = self.placement
        if pl is not None:
            sm = pl.smoothed
            out["frames"] = {"route": [str(r) for r in sm.route],
                             "position_m": [round(float(x), 3) for x in sm.position_m],
                             "uncertainty_m": [round(float(x), 3) for x in sm.uncertainty_m],
                             "confidence": [round(float(x), 4) for x in sm.confidence]}
        return out


def grown_id(walk_id: str, stretch: Stretch) -> str:
    """The index pass_id of a grown stretch: ``<walk>+<first frame, 5 digits>``."""
    return f"{walk_id}+{stretch.first:05d}"


def _grown_fingerprint(walk_fp: str, stretch: Stretch, positions: np.ndarray, sha: str) -> str:
    digest = hashlib.sha256(b"edge-grown-v1")
    digest.update(json.dumps([walk_fp, stretch.first, stretch.last, sha]).encode())
    digest.update(np.ascontiguousarray(positions, "<f8").tobytes())
    return digest.hexdigest()


def _refusal_before_placing(path: Path, known: dict[str, str]) -> str | None:
    """Why a pass is not a walk to grow from (it has a wheel, or is in the index already)."""
    from edge.passes import open_pass, pass_fingerprint

    try:
        with open_pass(path) as reader:
            meta = reader.meta
            fp = pass_fingerprint(reader) if reader.complete else None
    except PassError as exc:   # damaged or not a pass: this walk is refused, the others go on
        return str(exc)
    if meta.get("gt_source") not in (None, "none") or meta.get("source") not in (LOCALIZED, None):
        return (f"it has its own ground truth ({meta.get('gt_source')}, source "
                f"{meta.get('source')!r}): a surveyed pass joins the site with 'edge index add'")
    if fp is not None and fp in known:
        return f"already grown as {known[fp]}"
    return None


def grow_site(index_path: str | Path, model_path: str | Path, walks: list[str | Path],
              policy: AcceptPolicy | None = None, dry_run: bool = False, threads: int = 1,
              log=None) -> list[WalkResult]:
    """Place, judge and (unless ``dry_run``) add each walk of ``walks``; one result per walk."""
    from edge.index.build import model_sha256
    from edge.index.store import open_index
    from edge.site.place import place_walk, surveyed_localizer

    policy = policy or AcceptPolicy()
    index_path, model_path = Path(index_path), Path(model_path)
    sha = model_sha256(model_path)
    with open_index(index_path) as ix:
        ix.check_for_writing()
        if ix.model(sha, missing_ok=True) is None:
            raise IndexStoreError(f"index {index_path} holds no encodings by model {model_path} "
                                  f"(sha256 {sha[:12]}); grow with the model the site was "
                                  "indexed with")
        grown = grown_passes(ix)
    known: dict[str, str] = {}
    for pid, entry in grown.items():
        known.setdefault(str(entry.get("from_fingerprint")), entry.get("from_pass") or pid)
    localizer = None
    results = []
    for n, walk in enumerate(walks, 1):
        walk = Path(walk)
        walk_id = walk.stem
        reason = _refusal_before_placing(walk, known)
        if reason is not None:
            status = "already grown" if reason.startswith("already") else "refused"
            results.append(WalkResult(walk, walk_id, status, reason=reason))
            _say(log, f"[{n}/{len(walks)}] {walk_id}: {status}: {reason}")
            continue
        if localizer is None:
            localizer = surveyed_localizer(index_path, model_path, sorted(grown), threads=threads)
        t0 = time.monotonic()
        try:
            placement = place_walk(walk, localizer, sha)
        except PassError as exc:   # cut off, or empty: say so and go on with the others
            results.append(WalkResult(walk, walk_id, "refused", reason=str(exc)))
            _say(log, f"[{n}/{len(walks)}] {walk_id}: refused: {exc}")
            continue
        walk_id = str(placement.meta.get("pass_id") or walk.stem)
        stretches = judge(placement, policy)
        accepted = [s for s in stretches if s.accepted]
        result = WalkResult(walk, walk_id, "refused", stretches, placement=placement)
        taken = _taken_ids(index_path, [grown_id(walk_id, s) for s in accepted])
        if not accepted:
            result.reason = "; ".join(sorted({s.reason for s in stretches}))
        elif taken:
            result.reason = (f"the index already holds {', '.join(taken)} from another walk of "
                             f"the same name; give this walk another pass_id (another name)")
        elif dry_run:
            result.status = "would grow"
            result.added = [grown_id(walk_id, s) for s in accepted]
        else:
            result.added = _add_stretches(index_path, placement, accepted, walk_id, sha)
            result.status = "grown"
            known[placement.fingerprint] = walk_id
        kept = sum(s.frames for s in accepted)
        _say(log, f"[{n}/{len(walks)}] {walk_id}: {result.status}, {kept} of {len(placement)} "
                  f"frames in {len(accepted)} stretch(es) ({time.monotonic() - t0:.1f} s)"
                  + (f": {result.reason}" if result.reason else ""))
        results.append(result)
    return results


def _taken_ids(index_path: Path, ids: list[str]) -> list[str]:
    """Which of ``ids`` the index holds already (a walk of the same name grown before)."""
    from edge.index.store import open_index

    with open_index(index_path) as ix:
        return [i for i in ids if ix.pass_row(i) is not None]


def _add_stretches(index_path: Path, placement, accepted: list[Stretch], walk_id: str,
                   sha: str) -> list[str]:
    """Write the accepted stretches of one walk into the index, in one transaction."""
    from edge import __version__
    from edge.index.store import open_index

    added = []
    with open_index(index_path) as ix, ix.transaction():
        for s in accepted:
            sel = slice(s.first, s.last + 1)
            positions = np.asarray(s.positions_m, np.float64)
            pid = grown_id(walk_id, s)
            meta = {k: v for k, v in placement.meta.items()
                    if k not in ("frames", "complete", "pass_id", "route")}
            meta.update(pass_id=pid, route=s.route, source=LOCALIZED, gt_source="localized")
            meta[GROWN] = {
                "from_pass": walk_id, "from_fingerprint": placement.fingerprint,
                "from_path": str(placement.path.resolve()), "frames": [s.first, s.last],
                "model": sha, "placed_against": placement.placed_against,
                "confidence": s.figures["confidence"], "uncertainty_m": s.figures["uncertainty_m"],
                "agreement": s.figures["agreement"], "speed_mps": s.figures["speed_mps"],
                "grown_wall": time.time(), "software_version": f"edge {__version__}",
            }
            ix.index_pass(meta, placement.t_mono[sel], placement.t_wall[sel], positions, sha,
                          placement.encodings[sel], path=str(placement.path.resolve()),
                          fingerprint=_grown_fingerprint(placement.fingerprint, s, positions, sha))
            added.append(pid)
    return added


def site_status(index_path: str | Path) -> dict:
    """``{"surveyed": [...], "grown": [...]}``: the index's passes, grown ones with provenance."""
    from edge.index.store import open_index

    with open_index(index_path) as ix:
        rows = ix.passes()
    surveyed, grown = [], []
    for row in rows:
        entry = provenance(row)
        item = {"pass_id": row["pass_id"], "route": row["route"], "n_frames": row["n_frames"]}
        if entry is None:
            surveyed.append(item)
        else:
            grown.append({**item, **entry})
    grown.sort(key=lambda g: (g.get("grown_wall") or 0, g["pass_id"]))
    return {"surveyed": surveyed, "grown": grown}


def parse_since(text: str) -> float:
    """Epoch seconds of ``--since`` ``YYYY-MM-DD`` or ``YYYY-MM-DDTHH:MM[:SS]`` (UTC unless an
    offset is given)."""
    from datetime import UTC, datetime

    try:
        when = datetime.fromisoformat(text.strip().replace("Z", "+00:00"))
    except ValueError:
        raise ConfigError(f"--since {text!r}: expected a date such as 2026-12-17 or "
                          "2026-12-17T09:30 (UTC)") from None
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    return when.timestamp()


def shrink_site(index_path: str | Path, since: float | None = None,
                ids: list[str] | tuple = (), dry_run: bool = False) -> list[str]:
    """Delete the grown passes grown at or after ``since`` (epoch s), or named by ``ids``
    (a grown pass_id, or the walk it came from); returns the pass_ids deleted (or that
    would be, with ``dry_run``).  Surveyed passes named in ``ids`` are refused."""
    from edge.index.store import open_index

    if since is None and not ids:
        raise ConfigError("edge site shrink: say what to remove: --since DATE or --pass ID")
    with open_index(index_path) as ix:
        ix.check_for_writing()
        grown = grown_passes(ix)
        names = {str(i) for i in ids}
        surveyed = sorted(names & {r["pass_id"] for r in ix.passes()} - set(grown))
        if surveyed:
            raise ConfigError(f"--pass {', '.join(surveyed)}: surveyed, not grown; "
                              "'edge site shrink' removes only grown passes")
        chosen = sorted(
            pid for pid, entry in grown.items()
            if (since is not None and float(entry.get("grown_wall") or 0) >= since)
            or pid in names or entry.get("from_pass") in names)
        unknown = sorted(names - set(chosen) - {grown[p].get("from_pass") for p in chosen})
        if unknown:
            raise ConfigError(f"--pass {', '.join(unknown)}: no such grown pass or walk in "
                              f"{index_path} ('edge site status' lists them)")
        if chosen and not dry_run:
            with ix.transaction():
                for pid in chosen:
                    ix._delete_pass(pid)
    return chosen


def _say(log, text: str) -> None:
    if log is not None:
        print(text, file=log, flush=True)
