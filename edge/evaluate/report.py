"""The writer: ``results.json`` -> ``report.md`` and ``figures/*.png``.

Results are data (:mod:`edge.evaluate.summary`); this module only formats
them, beside the paper's Table 4 (:data:`edge.evaluate.config.PAPER_TABLE4`).
:func:`render_markdown` is pure (results in, text out) so it can be tested
on a hand-made results file; :func:`write_report` adds the figures.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from edge.evaluate.config import FAST_CELLS, FAST_SPILL, PAPER_TABLE4
from edge.evaluate.protocol import BOOTSTRAP_DRAWS, BOOTSTRAP_RUNS, expected_auc, random_error_cdf


def _f(x, fmt="{:.1f}") -> str:
    return "-" if x is None else fmt.format(x)


def _not_run(r: dict) -> str:
    return f"not run: {r['status']}"


def expected_random_auc(results: dict) -> float | None:
    """RANDOM's AUC for uniform positions on each route, weighted by the route's query frames."""
    passes = results["meta"]["passes"]
    if not passes:
        return None
    total = sum(p["n_frames"] for p in passes)
    routes = sorted({p["route"] for p in passes})
    value = 0.0
    for route in routes:
        ps = [p for p in passes if p["route"] == route]
        frames = sum(p["n_frames"] for p in ps)
        length = float(np.mean([p["length_m"] for p in ps]))
        value += frames / total * expected_auc(random_error_cdf(length))
    return value


def table4(results: dict, setting: str = "all") -> list[str]:
    """Markdown lines of the Table-4 comparison for one database setting."""
    lines = [
        "| Method | Metric | mean (cm) | std (cm) | AUC min | AUC max | <= 1 m | <= 2 m "
        "| paper mean | paper std | paper AUC |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in results["rows"]:
        name, _, metric = r["label"].partition(" ")
        paper = PAPER_TABLE4.get(r["label"])
        pcols = (f"{paper[0]:.1f} | {paper[1]:.1f} | {paper[2]:.2f}-{paper[3]:.2f}"
                 if paper else "- | - | -")
        s = r.get("settings", {}).get(setting) if r.get("status") == "ok" else None
        if s is None:
            why = _not_run(r) if r.get("status") != "ok" else f"no {setting} database"
            lines.append(f"| {name} | {metric or '-'} | {why} | | | | | | {pcols} |")
            continue
        lines.append(
            f"| {name} | {metric or '-'} | {s['mean_cm']:.1f} | {s['std_cm']:.1f} | "
            f"{s['auc_min']:.2f} | {s['auc_max']:.2f} | {100 * s['within_cm']['100']:.0f} % | "
            f"{100 * s['within_cm']['200']:.0f} % | {pcols} |"
        )
    return lines


def settings_table(results: dict) -> list[str]:
    """Mean error and AUC range per database setting, without and with the filter."""
    cols = [("all", "all passes"), ("all+filter", "all + filter"), ("same", "same device"),
            ("same+filter", "same + filter"), ("cross", "cross device"),
            ("cross+filter", "cross + filter")]
    lines = ["| Method | " + " | ".join(c[1] for c in cols) + " |",
             "| --- |" + " ---: |" * len(cols)]
    for r in results["rows"]:
        if r.get("status") != "ok":
            lines.append(f"| {r['label']} | {_not_run(r)} |" + " |" * (len(cols) - 1))
            continue
        cells = []
        for key, _ in cols:
            s = r["settings"].get(key)
            cells.append("-" if s is None else
                         f"{s['mean_cm']:.0f} cm ({s['auc_min']:.1f}-{s['auc_max']:.1f})")
        lines.append(f"| {r['label']} | " + " | ".join(cells) + " |")
    return lines


def fast_table(results: dict, setting: str = "all") -> list[str]:
    """The real-time fast path beside its exact row: mean error, AUC range, change, with filter.

    Empty when the results have no fast-path rows (``Row.fast``).
    """
    rows = [r for r in results["rows"] if r.get("status") == "ok"]
    fast = {(r["method"], r["encoding"], r["scoring"], r["fast"]): r for r in rows if r.get("fast")}
    if not fast:
        return []

    def cols(r, base):
        s = (r or {}).get("settings", {}).get(setting)
        if s is None:
            return ["-", "-"] + ([] if base is None else ["-"])
        out = [f"{s['mean_cm']:.1f}", f"{s['auc_min']:.2f}-{s['auc_max']:.2f}"]
        if base is not None:
            out.append("-" if not base else f"{100 * (s['mean_cm'] - base) / base:+.1f} %")
        return out

    def filt(r):
        s = (r or {}).get("settings", {}).get(f"{setting}+filter")
        return "-" if s is None else f"{s['mean_cm']:.1f}"

    lines = ["| Method | exact mean (cm) | exact AUC | fast encoder mean (cm) | fast encoder AUC "
             "| change | fast + projected mean (cm) | fast + projected AUC | change "
             "| + filter: exact / fast / fast + projected (cm) |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in rows:
        if r.get("fast"):
            continue
        key = (r["method"], r["encoding"], r["scoring"])
        enc, proj = fast.get((*key, "cells")), fast.get((*key, "cells+projected"))
        if enc is None and proj is None:
            continue
        s = r["settings"].get(setting)
        base = None if s is None else s["mean_cm"]
        lines.append(f"| {r['label']} | " + " | ".join(
            cols(r, None) + cols(enc, base or 0.0) + cols(proj, base or 0.0)
            + [f"{filt(r)} / {filt(enc)} / {filt(proj)}"]) + " |")
    return lines


def route_table(results: dict) -> list[str]:
    routes = results["meta"]["routes"]
    lines = ["| Method | route id (frames) | route id (passes) | route id, filter (frames) | "
             "filter error when right (cm) | std of pass means (cm) | "
             + " | ".join(f"{r} mean (cm)" for r in routes) + " |",
             "| --- | ---: | ---: | ---: | ---: | ---: |" + " ---: |" * len(routes)]
    for r in results["rows"]:
        if r.get("status") != "ok":
            lines.append(f"| {r['label']} | {_not_run(r)} |" + " |" * (len(routes) + 4))
            continue
        rid = r.get("route_id")
        a = "-" if not rid else f"{100 * rid['frame_accuracy']:.1f} % of {rid['frames']}"
        b = "-" if not rid else f"{100 * rid['pass_accuracy']:.0f} % of {rid['passes']}"
        c = ("-" if not rid or "filter_frame_accuracy" not in rid
             else f"{100 * rid['filter_frame_accuracy']:.1f} %")
        d = "-" if not rid else _f(rid.get("filter_mean_cm_when_right"))
        per = " | ".join(_f(r["per_route_mean_cm"].get(x)) for x in routes)
        lines.append(f"| {r['label']} | {a} | {b} | {c} | {d} | {_f(r.get('pass_mean_std_cm'))} "
                     f"| {per} |")
    return lines


def render_markdown(results: dict, source: str = "", preset_name: str = "",
                    figures: dict[str, str] | None = None, notes: list[str] | None = None) -> str:
    """The whole report as Markdown text (``notes``: extra bullet points on the setup).

    Sections, in order: the set-up, Table 4 (:func:`_table4_section`), the
    single-device and filter tables (:func:`_settings_section`), the fast
    path (:func:`_fast_section`), route identification
    (:func:`_route_section`), notes and figures (:func:`_appendix`).
    """
    lines = [*_setup_section(results, source, preset_name), *_table4_section(results),
             *_settings_section(results), *_fast_section(results), *_route_section(results),
             *_appendix(notes, figures)]
    return "\n".join(lines).rstrip() + "\n"


def _setup_section(results: dict, source: str, preset_name: str) -> list[str]:
    """Title and the data, vocabularies, protocol, frames and timings of the run."""
    meta = results["meta"]
    passes = meta["passes"]
    pre = meta["preset"]
    devices = sorted({p["device"] for p in passes})
    t = meta.get("timings_s", {})
    return [
        "# edge evaluate: appearance-based localization, descriptor comparison",
        "",
        f"Data: {source or 'passes'}; {len(meta['routes'])} routes ({', '.join(meta['routes'])}), "
        f"{len(passes)} passes, {sum(p['n_frames'] for p in passes)} frames, devices: "
        f"{', '.join(devices)}.",
        f"Vocabularies ({preset_name or 'custom'} preset): HA-{pre['k_ha']}, VLAD-{pre['k_vlad']}, "
        f"k-means {pre['kmeans_iterations']} iterations on {pre['frames_per_pass']} frames x "
        f"{pre['descriptors_per_frame']} descriptors per training pass, one vocabulary per "
        "(route, held-out pass, method, encoding).",
        f"Protocol: leave-one-journey-out; each query frame against every frame of the other "
        f"passes of its route; best match's ground truth is the estimate; errors in cm pooled "
        f"over routes and passes; bootstrap {BOOTSTRAP_RUNS} runs x {BOOTSTRAP_DRAWS} draws "
        f"(seed {meta['seed']}); CDF over 100 bins 0-50 m; AUC = trapezoid of the CDF, max 99.",
        f"Frames evaluated: one in {meta.get('frame_stride', 1)} of each pass, as "
        "query and as database frame; descriptor backend: "
        f"{meta.get('backend', 'graph')}.",
        "Time per stage (s): " + ", ".join(f"{k} {v:.0f}" for k, v in t.items()) + ".",
        "",
    ]


def _table4_section(results: dict) -> list[str]:
    """The paper's Table 4 beside this run's, and RANDOM's sanity check."""
    lines = [
        "## Table 4: all other passes of the route, per-frame best match",
        "",
        *table4(results, "all"),
        "",
        "The paper's columns are its Table 4 (RSM dataset, single device). Std here is over all "
        "queries, as docs/METHOD.md defines it. The paper's sigma (38.8 cm for SF_GABOR chi2) cannot "
        "be that: its own CDFs put most errors under 1 m with a tail beyond 2.5 m, which gives a "
        "per-query spread larger than the mean; it is more likely a spread over runs or passes, "
        "so the std of per-pass mean errors is listed in the route table below.",
    ]
    exp = expected_random_auc(results)
    rnd = next((r for r in results["rows"] if r["method"] == "random" and r.get("status") == "ok"), None)
    if exp is not None and rnd:
        s = rnd["settings"]["all"]
        exact = rnd.get("expected_auc")
        lines += ["", f"Sanity check: RANDOM's AUC {s['auc_min']:.2f}-{s['auc_max']:.2f}; a uniformly "
                  "random match on exactly these queries and databases has expected AUC "
                  + (f"{exact:.2f}" if exact is not None else "-")
                  + f", and {exp:.2f} if positions were uniform along the corridors."]
    return lines


def _settings_section(results: dict) -> list[str]:
    """The single-device table and the filter / same / cross database settings."""
    return [
        "",
        "## Single-device table",
        "",
        *table4(results, "same"),
        "",
        "## Temporal filter, single- and cross-device databases",
        "",
        "Mean error and AUC range; `+ filter` runs edge.localize's GridFilter over the query pass "
        "(route given) with the same kernel rows; `same`/`cross` keep only database passes of the "
        "query's own / the other device profile (paper Fig. 9c).",
        "",
        *settings_table(results),
        "",
    ]


def _fast_section(results: dict) -> list[str]:
    """The real-time fast path beside its exact rows (nothing when the run had none)."""
    ft = fast_table(results)
    if not ft:
        return []
    return [
        "## Real-time fast path",
        "",
        "The exact row beside the fast path of docs/REALTIME.md, same vocabularies, queries "
        "and protocol (all other passes of the route). Fast encoder: HA through "
        f"edge.vocab.cells.word_cells(vocabulary, cells={FAST_CELLS}, spill={FAST_SPILL:g}) "
        "(best cell, then best word of that cell, whose words include those spilled from "
        "neighbouring cells, chosen on the vocabulary's training samples; the histogram of "
        "the fast ONNX graph), scored with the exact chi2 "
        "kernel. Fast + projected: the same histograms scored with "
        "edge.index.fast.projected_kernel (chi2 feature map projected on 32 directions, exact "
        "chi2 re-ranking of the 100 best rows and of the 100 best by the query's 16 rarest "
        "words); its filter column is fed as on the wearable, by the windowed query "
        "(edge.index.windowed) through the filter. Change: of the mean error, relative to the "
        "exact row. AUC: bootstrap min-max.",
        "",
        *ft,
        "",
    ]


def _route_section(results: dict) -> list[str]:
    """Route identification and the per-route errors."""
    return [
        "## Route identification and per-route errors",
        "",
        "Route not given: the query is encoded with its own route's held-out vocabulary and with "
        "one vocabulary of every other route (the one trained without that route's first pass), "
        "scored against all frames of each route; the route whose best score stands most standard "
        "deviations above that route's scores wins (per frame; per pass: summed over frames). "
        "With the filter: each route's kernel row is standardised ((s - mean) / std) and one "
        "GridFilter runs over all routes' frames; its route after each frame is counted, and its "
        "position error over the frames where that route is right.",
        "",
        *route_table(results),
    ]


def _appendix(notes: list[str] | None, figures: dict[str, str] | None) -> list[str]:
    """Notes on the run and the figures, each section only when there is something to show."""
    lines: list[str] = []
    if notes:
        lines += ["", "## Notes on this run", ""] + [f"- {n}" for n in notes]
    if figures:
        lines += ["", "## Figures", ""]
        for title, rel in figures.items():
            lines += [f"### {title}", "", f"![{title}]({rel})", ""]
    return lines


def write_report(results_path: Path, out: Path, source: str = "", preset_name: str = "",
                 extra_timings: dict[str, float] | None = None,
                 notes: list[str] | None = None) -> Path:
    """Write ``out/report.md`` and ``out/figures/*.png`` from ``results_path``; returns the report."""
    from edge.evaluate import figures as F

    results = json.loads(Path(results_path).read_text())
    if extra_timings:
        results["meta"].setdefault("timings_s", {}).update(extra_timings)
    fdir = Path(out) / "figures"
    fdir.mkdir(parents=True, exist_ok=True)
    figs: dict[str, str] = {}
    if F.ok_rows(results):
        figs["Error CDFs of all methods (paper Fig. 8)"] = F.plot_cdfs(results, fdir / "cdf.png")
        rank = F.ranked(results)
        if rank:
            best = rank[0]["label"]
            figs[f"{best}: databases and temporal filter"] = F.plot_settings(
                results, fdir / "settings.png", best)
            chi2 = [r for r in rank if r["scoring"] == "chi2"]
            k = F.plot_kernel(results, fdir / "kernel.png", (chi2 or rank)[0]["label"])
            if k:
                figs[f"{(chi2 or rank)[0]['label']} kernel of one query pass (paper Fig. 7)"] = k
            tr = F.plot_trajectories(results, fdir / "trajectories.png")
            if tr:
                figs["Estimated vs true position (paper Fig. 9)"] = tr
    rel = {k: str(Path(v).relative_to(out)) for k, v in figs.items()}
    text = render_markdown(results, source=source, preset_name=preset_name, figures=rel,
                           notes=notes)
    from edge.atomic import write_text

    return write_text(Path(out) / "report.md", text)
