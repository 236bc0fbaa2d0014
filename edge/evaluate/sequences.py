"""Place recognition between a reference and a query image sequence (Nordland, VPR-Bench).

Sequence A is the reference (database), B the queries.  Which references
show each query's place comes from :mod:`edge.evaluate.groundtruth`:
identity correspondence within ``+-tolerance`` frames by default, or a
VPR-Bench file, a correspondence CSV or a ground-truth matrix; the folders
may then hold different numbers of images.  Both are imported once as
passes under ``OUT/sequences``.  Per row, the vocabulary is trained on A's
descriptor samples only (B is never seen), both sequences are encoded with
it, and B's frames are scored against all of A's: a ``(Q, R)`` similarity
matrix, judged three ways by the literature's metrics
(:mod:`edge.evaluate.placerec`: recall@1, recall@5, the area under the
precision-recall curve of best-match claims):

- ``single``: each query frame alone (its best-scoring reference);
- ``filter``: the temporal filter of :mod:`edge.localize` along the
  reference frames, causal over the queries in order (:mod:`edge.evaluate.seqfilter`);
- ``seqslam``: SeqSLAM's sequence matching over the last ``ds`` queries
  (:mod:`edge.evaluate.seqslam`).

Per row, ``OUT/curves/<row>.npz`` keeps the similarity matrix and the
curves the figures are drawn from.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import numpy as np

from edge.errors import EvaluationError
from edge.evaluate import cache
from edge.evaluate.config import FAST_CELLS, FAST_SPILL, Preset, Row, fast_params
from edge.evaluate.dataset import PassInfo, list_passes
from edge.evaluate.features import encoding_path, sample_path, window_mode
from edge.evaluate.groundtruth import GroundTruth, identity, load_ground_truth
from edge.evaluate.kernels import kernel
from edge.evaluate.pipeline import encode_job, method_status, sample_job, task_key
from edge.evaluate.placerec import average_precision, precision_recall, recall_curve
from edge.evaluate.seqslam import CONTRAST_WINDOW, SEQUENCE_LENGTH, VELOCITIES, sequence_scores
from edge.evaluate.vocabularies import cells_ref, train, vocab_ref

#: The ways each row's similarity matrix is judged, in report order.
VARIANTS = ("single", "filter", "seqslam")
#: recall@N is reported for N = 1 .. RECALL_N.
RECALL_N = 25


def sequence_ground_truth(dir_a: Path, dir_b: Path, ground_truth: Path | None = None,
                          tolerance: int = 2) -> GroundTruth:
    """The ground truth of queries ``dir_b`` against references ``dir_a``.

    ``ground_truth``: a file :func:`edge.evaluate.groundtruth.load_ground_truth`
    reads (``None``: identity within ``+-tolerance`` frames).
    """
    from edge.importers.common import list_images

    for what, folder in (("reference", dir_a), ("query", dir_b)):
        if not Path(folder).is_dir():
            raise EvaluationError(f"{what} sequence folder {folder} does not exist; give a "
                                  "folder of images")
    refs, queries = list_images(Path(dir_a)), list_images(Path(dir_b))
    if ground_truth is None:
        return identity(len(queries), len(refs), tolerance)
    return load_ground_truth(Path(ground_truth), [p.name for p in queries],
                             [p.name for p in refs], tolerance)


def _pass_id(tag: str, folder: Path) -> str:
    """``A_summer``; a VPR-Bench ``ref``/``query`` folder is named with its dataset."""
    folder = folder.resolve()
    name = folder.name
    if name in ("ref", "query") and folder.parent.name:
        name = f"{folder.parent.name}-{name}"
    return f"{tag}_{re.sub(r'[^A-Za-z0-9_.-]', '_', name)[:48]}"


def import_sequences(dir_a: Path, dir_b: Path, out: Path) -> tuple[PassInfo, PassInfo]:
    """Import both folders as passes (once) and return ``(references, queries)``.

    A pass already under ``out/sequences`` is reused only if it was imported
    from the same folder with the same number of images.
    """
    from edge.importers.common import list_images
    from edge.importers.sequence import import_sequence
    from edge.passes import open_pass

    target = Path(out) / "sequences"
    infos = []
    for tag, folder in (("A", Path(dir_a)), ("B", Path(dir_b))):
        if not folder.is_dir():
            raise EvaluationError(f"sequence folder {folder} does not exist; give a folder of images")
        pid = _pass_id(tag, folder)
        path = target / pid / f"{pid}.pass"
        if not (path / "pass.sqlite").is_file():
            import_sequence(folder.resolve(), path.parent, route="sequence", pass_id=pid)
        else:
            with open_pass(path) as p:
                source, n = p.meta.get("source_frames"), len(p)
            images = len(list_images(folder))
            if Path(str(source)).resolve() != folder.resolve() or n != images:
                raise EvaluationError(
                    f"{path} holds {n} frames imported from {source}, not the {images} images "
                    f"of {folder.resolve()}; give another --out for another dataset")
        infos.append(list_passes(path.parent)[0])
    return infos[0], infos[1]


def judge(scores: np.ndarray, truth: GroundTruth, length: int = SEQUENCE_LENGTH,
          filtered: tuple | None = None) -> dict:
    """The three variants' metrics and curves of one ``(Q, R)`` similarity matrix.

    ``filtered``: the filter's ``(ranked, estimates, confidence)`` when it did not
    run on ``scores`` (:func:`edge.evaluate.seqfilter.device_filtered_scores`);
    ``None``: :func:`~edge.evaluate.seqfilter.filtered_scores` of ``scores``.
    Returns ``{variant: {"recall@1", "recall@5", "pr_auc", "recall_curve" (RECALL_N,),
    "precision" (Q,), "recall" (Q,)}}`` for the variants of :data:`VARIANTS`.
    """
    from edge.evaluate.seqfilter import filtered_scores

    filtered, _, confidence = filtered_scores(scores) if filtered is None else filtered
    matrices = {"single": (scores, None), "filter": (filtered, confidence),
                "seqslam": (sequence_scores(scores, length), None)}
    out = {}
    for name, (m, conf) in matrices.items():
        curve = recall_curve(m, RECALL_N, truth)
        precision, recall, _ = precision_recall(m, truth, confidence=conf)
        out[name] = {"recall@1": float(curve[0]), "recall@5": float(curve[4]),
                     "pr_auc": average_precision(precision, recall), "recall_curve": curve,
                     "precision": precision, "recall": recall}
    return out


def _row_result(row: Row, scores: np.ndarray, truth: GroundTruth, length: int,
                out: Path, filtered: tuple | None = None) -> dict:
    judged = judge(scores, truth, length, filtered)
    curves = {f"{v}_{k}": judged[v][k] for v in VARIANTS
              for k in ("recall_curve", "precision", "recall")}
    path = cache.save_npz(Path(out) / "curves" / f"{row.key}.npz",
                          scores=np.asarray(scores, np.float32), **curves)
    result = {"label": row.label, "method": row.method, "encoding": row.encoding,
              "scoring": row.scoring, "status": "ok", "queries": truth.n_queries,
              "database": truth.n_references, "curves": str(path)}
    for v in VARIANTS:
        result[v] = {k: judged[v][k] for k in ("recall@1", "recall@5", "pr_auc")}
        result[v]["recall_curve"] = [round(float(x), 6) for x in judged[v]["recall_curve"]]
    result.update({k: judged["single"][k] for k in ("recall@1", "recall@5", "pr_auc")})
    return result


def evaluate_sequences(
    dir_a: Path, dir_b: Path, out: Path, rows: list[Row], preset: Preset, jobs: int = 1,
    seed: int = 0, tolerance: int = 2, backend: str = "graph", scheduler: str | None = None,
    ground_truth: Path | None = None, seqslam_length: int = SEQUENCE_LENGTH,
    window_policy: str = "consecutive",
) -> Path:
    """Run every row on the pair; writes and returns ``out/sequence_results.json``.

    ``dir_a``: the references, ``dir_b``: the queries; ``ground_truth``: a
    file of :mod:`edge.evaluate.groundtruth` (``None``: identity within
    ``+-tolerance`` frames, which also widens a correspondence CSV);
    ``seqslam_length``: SeqSLAM's ``ds``; ``window_policy``: how space-time
    windows are filled (:data:`edge.evaluate.features.WINDOW_POLICIES`).  The ground truth is read and
    checked before any image is imported.  Samples and encodings are tasks
    of the batch engine (:mod:`edge.batch`) of ``jobs`` local workers or of
    ``scheduler``'s cluster.
    """
    from edge.batch import open_engine

    if int(seqslam_length) != seqslam_length or seqslam_length < 1:
        raise EvaluationError(f"SeqSLAM sequence length {seqslam_length}: give 1 or more frames")
    window_mode("st_gabor", window_policy)        # an unknown policy is refused first
    truth = sequence_ground_truth(dir_a, dir_b, ground_truth, tolerance)
    out = Path(out).resolve()
    with open_engine(jobs, scheduler, shared=out / "cache") as engine:
        return _sequences_on(engine, dir_a, dir_b, out, rows, preset, seed, tolerance, backend,
                             truth, int(seqslam_length), window_policy)


def _sequences_on(engine, dir_a: Path, dir_b: Path, out: Path, rows: list[Row], preset: Preset,
                  seed: int, tolerance: int, backend: str, truth: GroundTruth,
                  seqslam_length: int, policy: str = "consecutive") -> Path:
    start = time.perf_counter()
    a, b = import_sequences(dir_a, dir_b, out)
    if (b.n_frames, a.n_frames) != truth.shape:
        raise EvaluationError(
            f"the imported sequences have {b.n_frames} queries and {a.n_frames} references, the "
            f"ground truth {truth.shape[0]} x {truth.shape[1]}; give another --out")
    cdir = Path(out) / "cache"
    pairs = cache.save_npz(Path(out) / "curves" / "ground_truth.npz",
                           **dict(zip(("queries", "references"), truth.pairs(), strict=True)))
    status = {row.method: method_status(row.method, backend) for row in rows}
    refs_of: dict[Row, list | None] = {}
    for row in rows:
        if status[row.method] or row.method == "random":
            continue
        refs_of[row] = None
        if row.encoding in ("ha", "vlad"):
            spath = sample_path(cdir, a, row.method, preset.frames_per_pass,
                                preset.descriptors_per_frame, seed, backend, policy)
            smp = engine.map("samples", sample_job, [(cdir, a, row.method, preset, seed,
                                                      backend, policy)], [task_key(spath)],
                             desc=f"{row.label} samples", unit="pass")
            k = preset.k_ha if row.encoding == "ha" else preset.k_vlad
            ref = vocab_ref(cdir, "sequence", b.pass_id, row.method, row.encoding, k, smp,
                            preset.kmeans_iterations, seed)
            train(ref, row.method, "sequence", [a.pass_id], smp, k,
                  preset.kmeans_iterations, seed)
            if row.fast:   # the exact row's words, searched through the fast path's cells
                ref = cells_ref(ref, FAST_CELLS, seed, FAST_SPILL, smp,
                                params=fast_params(row.method))
            refs_of[row] = [ref]
    # each sequence is described once per method, and encoded under all of its rows' vocabularies
    encoded: dict[tuple[str, str], str] = {}
    for method in dict.fromkeys(r.method for r in refs_of):
        mine = [r for r in refs_of if r.method == method]
        refs = list(dict.fromkeys(v for r in mine for v in (refs_of[r] or [])))
        vrefs = refs or None
        keys = [task_key(*[encoding_path(cdir, s, method, v, backend, 1, policy)
                           for v in (vrefs or [None])]) for s in (a, b)]
        label = "/".join(r.label for r in mine)
        enc_a, enc_b = engine.map("encodings", encode_job,
                                  [(cdir, a, method, vrefs, backend, 1, policy),
                                   (cdir, b, method, vrefs, backend, 1, policy)], keys,
                                  desc=f"{label} encodings", unit="sequence")
        for i, v in enumerate(vrefs or [None]):
            name = v.name if v is not None else "raw"
            encoded[(method, name, "a")], encoded[(method, name, "b")] = enc_a[i], enc_b[i]
    results = []
    for row in rows:
        if status[row.method]:
            results.append({"label": row.label, "status": status[row.method]})
            continue
        filtered = None
        if row.method == "random":
            K = kernel("random", np.zeros((b.n_frames, 1)), np.zeros((a.n_frames, 1)), seed=seed)
        else:
            name = refs_of[row][0].name if refs_of[row] else "raw"
            scoring = "chi2_projected" if row.fast == "cells+projected" else row.scoring
            enc_q = np.load(encoded[(row.method, name, "b")])
            enc_r = np.load(encoded[(row.method, name, "a")])
            K = kernel(scoring, enc_q, enc_r, seed=seed)
            if row.fast == "cells+projected":  # the filter as the wearable feeds it
                from edge.evaluate.seqfilter import device_filtered_scores

                filtered = device_filtered_scores(enc_q, enc_r, seed=seed % (2**32))
        results.append(_row_result(row, K, truth, seqslam_length, out, filtered))
    from edge.evaluate.seqfilter import FRAME_FILTER_PARAMS

    meta = {"database": a.to_dict(), "queries": b.to_dict(), "tolerance": tolerance,
            "ground_truth": {**truth.summary(), "pairs": str(pairs)}, "preset": preset.__dict__, "seed": seed,
            "seqslam": {"length": seqslam_length, "velocities": list(VELOCITIES),
                        "contrast_window": CONTRAST_WINDOW},
            "filter": FRAME_FILTER_PARAMS, "window_policy": policy,
            "windows": _window_facts(rows, a, backend),
            "seconds": round(time.perf_counter() - start, 1)}
    return cache.save_json(Path(out) / "sequence_results.json", {"meta": meta, "rows": results})


def _window_facts(rows: list[Row], info: PassInfo, backend: str) -> dict[str, int]:
    """Frames in each space-time method's window (methods of one frame left out)."""
    from edge.descriptors import get_method

    out = {}
    for m in sorted({r.method for r in rows} - {"random"}):
        if method_status(m, backend) is None:
            window = int(getattr(get_method(m), "WINDOW", 1))
            if window > 1:
                out[m] = window
    return out


def _cell(v: dict) -> str:
    return f"{v['recall@1']:.3f} | {v['recall@5']:.3f} | {v['pr_auc']:.3f}"


def write_sequence_report(results_path: Path, out: Path) -> Path:
    """``out/report.md`` with the place-recognition table and its figures (PNG beside it)."""
    from edge.atomic import write_text
    from edge.evaluate import seqfigures

    res = json.loads(Path(results_path).read_text())
    m = res["meta"]
    gt = m["ground_truth"]
    out = Path(out)
    unmatched = gt["queries"] - gt["queries_with_match"]
    lines = [
        "# edge evaluate: place recognition between two sequences",
        "",
        f"References A: {m['database']['pass_id']} ({m['database']['n_frames']} frames); queries "
        f"B: {m['queries']['pass_id']} ({m['queries']['n_frames']} frames). Ground truth: "
        f"{gt['source']} ({gt['mean_correct_per_query']:.1f} correct references per query on "
        f"average). Vocabularies (HA-{m['preset']['k_ha']}, VLAD-{m['preset']['k_vlad']}) "
        "trained on A only.",
        "",
    ]
    windows = m.get("windows") or {}
    if windows:
        listed = ", ".join(f"{k.upper()} {v}" for k, v in windows.items())
        if m.get("window_policy", "consecutive") == "still":
            lines += [f"Space-time methods ({listed} frames): each window is the encoded frame "
                      "repeated (--window-policy still), so they see no motion; their rows "
                      "compare appearance only.", ""]
        else:
            lines += [f"Space-time methods ({listed} frames) describe each frame with a window of "
                      "its neighbouring frames in the sequence. Where a dataset's frames are "
                      "seconds apart, as in many place-recognition datasets, such a window spans "
                      "that many times the walking time it spans in a video; --window-policy "
                      "still describes each frame by itself repeated instead.", ""]
    if unmatched:
        lines += [f"{unmatched} of {gt['queries']} queries have no correct reference: they are "
                  "left out of recall@k, and their claims count as false in precision.", ""]
    lines += [
        "| Method | recall@1 | recall@5 | PR AUC | filter recall@1 | filter recall@5 | "
        "filter PR AUC | SeqSLAM recall@1 | SeqSLAM recall@5 | SeqSLAM PR AUC |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in res["rows"]:
        if r["status"] != "ok":
            lines.append(f"| {r['label']} | not run: {r['status']} |" + " |" * 8)
        else:
            lines.append(f"| {r['label']} | " + " | ".join(_cell(r[v]) for v in VARIANTS) + " |")
    seq = m["seqslam"]
    lines += [
        "",
        "- **Single frame**: each query's best-scoring reference; recall@k counts a query "
        "found when a correct reference is among its k best; PR AUC is the average precision "
        "of best-match claims ranked by their score (at most recall@1).",
        "- **Filter**: the temporal filter of `edge localize` (GridFilter) along the reference "
        "frames, one reference frame per cell, a prior of about one reference frame per query "
        "frame, run causally over the queries in order. recall@1 is the share of its estimates "
        "(rounded to a frame) that are correct; recall@5 looks at the estimate and the four "
        "next most probable frames of its posterior; a claim's confidence for PR AUC is the "
        "posterior mass within 2 frames of the estimate. On the `fast+projected` rows the "
        "filter is fed as on the wearable: each query asks the windowed query "
        "(edge.index.windowed, a full search at least every 8 query frames, the filter's "
        "heaviest rows scored exactly) for the rows the belief plans; their single-frame and "
        "SeqSLAM columns score every reference by the projected query.",
        f"- **SeqSLAM**: the similarity matrix with local contrast enhancement (each score "
        f"standardised over +-{seq['contrast_window']} references), then the best sum along "
        f"straight lines over the last {seq['length']} query frames at "
        f"{min(seq['velocities']):g}-{max(seq['velocities']):g} reference frames per query "
        "frame; the line sums are ranked and claimed as single-frame scores are.",
        "",
    ]
    figures = [
        ("Precision-recall curves", seqfigures.plot_pr_curves(res, out / "pr_curves.png")),
        ("recall@N", seqfigures.plot_recall_at_n(res, out / "recall_at_n.png")),
    ]
    pairs = cache.load_npz(Path(gt["pairs"])) if gt.get("pairs") else None
    if pairs is not None:
        sim = seqfigures.plot_similarity(res, out / "similarity.png",
                                         (pairs["queries"], pairs["references"]))
        if sim is not None:
            figures.append(("Similarity matrix of the best row, ground truth overlaid", sim))
    for title, path in figures:
        lines += [f"![{title}]({Path(path).name})", ""]
    lines.append(f"Run time: {m.get('seconds', 0):.0f} s.")
    return write_text(out / "report.md", "\n".join(lines) + "\n")
