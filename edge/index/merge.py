"""One site's index from several: ``edge index merge A.sqlite B.sqlite --out C.sqlite``.

Several devices (or surveyors) index passes of one site into their own
files; :func:`merge_indexes` unions them into a new file:

- every input is first checked completely (:func:`edge.index.store.verify_index`);
  a damaged input is refused, and nothing is written;
- models are recorded once by their sha256 (a sha256 recorded with another
  encoding or dimension is refused by :meth:`Index.add_model`);
- a pass is identified by its content fingerprint: the same pass in two
  inputs is kept once, with every model's encodings of it; if two inputs
  hold the same pass's encodings by the same model, their checksums must
  agree; a pass_id whose content differs between inputs, or a route whose
  site differs, is a conflict and is refused, naming both files;
- the output is built in a temporary file beside ``out``, checked with
  :func:`verify_index`, and only then linked into place; an existing
  ``out`` is never overwritten.

Rows are copied through :meth:`Index.index_pass`, so the merged file is the
one indexing the passes one after the other would make (the first input's
passes first).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge.errors import IndexStoreError
from edge.progress import progress


@dataclass(frozen=True)
class MergeResult:
    """What :func:`merge_indexes` made: counts of passes and encodings kept and shared."""

    out: Path
    passes: int
    shared_passes: int
    models: int
    encodings: int


def _pass_encodings(ix, pass_id: str, model: dict) -> np.ndarray:
    """``(N, E) float32`` encodings of one pass by one model, in frame order."""
    from edge.index import codec

    rows = ix.conn.execute(
        "SELECT e.kind, e.words, e.counts, e.vector FROM encodings e JOIN frames f "
        "ON f.id = e.frame_id WHERE f.pass_id = ? AND e.model_sha256 = ? ORDER BY f.idx",
        (pass_id, model["sha256"])).fetchall()
    dim = int(model["dim"])
    out = np.empty((len(rows), dim), dtype=np.float32)
    for i, (kind, words, counts, vector) in enumerate(rows):
        out[i] = (codec.unpack_sparse(words, counts, dim) if kind == "sparse"
                  else codec.unpack_dense(vector, dim))
    return out


def _frames(ix, pass_id: str) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    rows = ix.conn.execute("SELECT t_mono, t_wall, position_m FROM frames WHERE pass_id = ? "
                           "ORDER BY idx", (pass_id,)).fetchall()
    arr = np.array(rows, dtype=np.float64).reshape(-1, 3)
    t_wall = None if any(r[1] is None for r in rows) else arr[:, 1]
    return arr[:, 0], t_wall, arr[:, 2]


def _model_fields(row: dict) -> dict:
    return {"sha256": row["sha256"], "method": row["method"], "encoding": row["encoding"],
            "scoring": row["scoring"], "dim": row["dim"], "window": row["window"],
            "vocab_k": row["vocab_k"], "vocab_route": row["vocab_route"],
            "vocab_trained_on": json.loads(row["vocab_trained_on"] or "[]"),
            "vocab_sha256": row["vocab_sha256"], "meta": json.loads(row["meta_json"] or "{}")}


def _checksum(ix, pass_id: str, sha: str) -> str | None:
    row = ix.conn.execute("SELECT checksum FROM indexed_passes WHERE pass_id = ? AND "
                          "model_sha256 = ?", (pass_id, sha)).fetchone()
    return row[0] if row else None


def merge_indexes(inputs: list[str | Path], out: str | Path, log=print) -> MergeResult:
    """Union the indexes ``inputs`` of one site into the new file ``out`` (see module docstring)."""
    from edge.atomic import remove_stale_temporaries, temporary_for
    from edge.index.store import open_index, verify_index

    inputs = [Path(p) for p in inputs]
    out = Path(out)
    if len(inputs) < 2:
        raise IndexStoreError("give at least two indexes to merge")
    if len({p.resolve() for p in inputs}) != len(inputs):
        raise IndexStoreError("the same index is given twice; give each input once")
    if out.exists():
        raise IndexStoreError(f"{out} exists; merge into a new file (an existing index is never "
                              "overwritten)")
    for p in inputs:
        if p.resolve() == out.resolve():
            raise IndexStoreError(f"--out {out} is one of the inputs; merge into a new file")
        problems, _ = verify_index(p)
        if problems:
            raise IndexStoreError(f"index {p} is damaged ({problems[0]}); check it with "
                                  f"'edge index verify --index {p}' and merge a sound copy")
    remove_stale_temporaries(out)
    tmp = temporary_for(out)
    try:
        result = _copy_all(inputs, tmp, out, open_index)
        problems, _ = verify_index(tmp)
        if problems:
            raise IndexStoreError(f"the merged index failed its check ({problems[0]}); "
                                  f"nothing was written to {out}")
        try:
            os.link(tmp, out)
        except FileExistsError:
            raise IndexStoreError(f"{out} appeared while merging; nothing was overwritten") from None
    finally:
        for leftover in (tmp, Path(f"{tmp}-wal"), Path(f"{tmp}-shm")):
            leftover.unlink(missing_ok=True)
    log(f"{out}: {result.passes} passes ({result.shared_passes} in more than one input), "
        f"{result.models} model(s), {result.encodings} pass encodings")
    return result


def _copy_all(inputs: list[Path], tmp: Path, out: Path, open_index) -> MergeResult:
    seen: dict[str, tuple[str, Path]] = {}      # pass_id -> (fingerprint, first input)
    sites: dict[str, tuple[str | None, Path]] = {}
    shared, encodings = set(), 0
    with open_index(tmp, create=True) as dst:
        for src_path in inputs:
            with open_index(src_path) as src:
                for model in src.models():
                    dst.add_model(**_model_fields(model))
                for route in src.routes():
                    site = route["site"]
                    if route["route"] in sites and sites[route["route"]][0] not in (None, site) \
                            and site is not None:
                        first = sites[route["route"]][1]
                        raise IndexStoreError(
                            f"route {route['route']} is of site {sites[route['route']][0]} in "
                            f"{first} and of site {site} in {src_path}: merge indexes of one site")
                    sites.setdefault(route["route"], (site, src_path))
                    dst.add_route(route["route"], site, route["spoken_name"], route["length_m"])
                rows = sorted(src.passes(), key=lambda r: r["pass_id"])
                for row in progress(rows, total=len(rows), desc=f"merging {src_path.name}",
                                    unit="pass"):
                    pid = row["pass_id"]
                    if pid in seen:
                        fp, first = seen[pid]
                        if fp != row["fingerprint"] or fp is None:
                            raise IndexStoreError(
                                f"pass {pid} has other content in {first} than in {src_path} "
                                f"(fingerprint {str(fp)[:12]} against {str(row['fingerprint'])[:12]}); "
                                "rename one of the passes and index it again, then merge")
                        shared.add(pid)
                    else:
                        seen[pid] = (row["fingerprint"], src_path)
                    meta = json.loads(row["meta_json"])
                    meta.setdefault("pass_id", pid)
                    meta.setdefault("route", row["route"])
                    meta["device_profile"] = row["device_profile"]
                    t_mono, t_wall, positions = _frames(src, pid)
                    for sha in src.conn.execute("SELECT model_sha256 FROM indexed_passes WHERE "
                                                "pass_id = ? ORDER BY model_sha256", (pid,)):
                        sha = sha[0]
                        theirs = _checksum(src, pid, sha)
                        mine = _checksum(dst, pid, sha)
                        if mine is not None:
                            if mine != theirs:
                                raise IndexStoreError(
                                    f"pass {pid} has other encodings by model {sha[:12]} in "
                                    f"{src_path} than in {seen[pid][1]}; merge after indexing "
                                    "it again with one model file")
                            continue
                        enc = _pass_encodings(src, pid, src.model(sha))
                        seconds = src.conn.execute(
                            "SELECT seconds FROM indexed_passes WHERE pass_id = ? AND "
                            "model_sha256 = ?", (pid, sha)).fetchone()[0]
                        dst.index_pass(meta, t_mono, t_wall, positions, sha, enc, path=row["path"],
                                       fingerprint=row["fingerprint"], seconds=seconds)
                        if _checksum(dst, pid, sha) != theirs:
                            raise IndexStoreError(
                                f"pass {pid}: the merged rows of model {sha[:12]} do not "
                                f"reproduce {src_path}'s checksum; nothing was written to {out}")
                        encodings += 1
        models = len(dst.models())
    return MergeResult(out, len(seen), len(shared), models, encodings)
