"""Run the fault-injection suite (tests/faults) and write the fault matrix, docs/RELIABILITY.md.

    python tools/fault_matrix.py --jobs 2          # every case, the slow ones included (9 minutes on 2 cores)
    python tools/fault_matrix.py --quick --jobs 2  # the default suite's cases only (1-1.5 minutes)

The cases are the suite's own (tests/faults/matrix.py holds the table of
commands, files and faults); each one appends its verdict to a log
($EDGE_FAULT_LOG), which this script tallies: rows are commands, columns
fault kinds, cells the cases tried and their verdicts.  The exit status is 0
only if there is no defect (no traceback, internal error, silent wrong
result, lost committed frame, hang, debris, undocumented status, unclear
error or failed resume).
"""

from __future__ import annotations

import argparse
import collections
import datetime
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))

from faults.harness import DEFECTS, GOOD  # noqa: E402
from faults.matrix import FAULTS  # noqa: E402

ROW_ORDER = ["record", "synth", "import", "pass info", "pass validate", "pass recover", "pass export",
             "describe", "vocab train", "vocab info", "graph build", "graph info", "index add",
             "index info", "index verify", "replay", "localize"]
SHORT = {"clean error": "err", "identical": "same"}


def run_suite(log: Path, quick: bool, jobs: int, extra: list[str]) -> int:
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/faults",
           "-m", "not slow" if quick else "slow or not slow"]
    if jobs > 1:
        cmd += ["-n", str(jobs)]
    env = dict(os.environ, EDGE_FAULT_LOG=str(log), EDGE_PROGRESS="0")
    return subprocess.run(cmd + extra, cwd=REPO, env=env).returncode


def tally(records):
    cells = collections.defaultdict(collections.Counter)
    for r in records:
        cells[(r["command"], r["fault"])][r["verdict"]] += 1
    return cells


def render(records, quick: bool, pytest_status: int) -> str:
    cells = tally(records)
    rows = [c for c in ROW_ORDER if any((c, f) in cells for f in FAULTS)]
    rows += sorted({c for c, _ in cells} - set(rows))
    totals = collections.Counter(r["verdict"] for r in records)
    lines = []
    add = lines.append
    add("# Reliability: the fault matrix")
    add("")
    add("What `edge` does when it meets damage or a fault: a process killed mid-write,")
    add("files with flipped bytes or cut short, a full disk, a read-only destination,")
    add("a path through a regular file.  The rule every case checks: the command")
    add("either stops with one clear `edge: error: ...` line and exit status 1 (or a")
    add("status it documents: `edge pass recover` exits 3 when it recovered a pass only")
    add("in part), with no traceback and no `edge: internal error` (status 70, a")
    add("defect), or gives exactly the answer it gives on the undamaged input; no")
    add("committed frame is ever lost (every frame whose bytes, CRC and time were")
    add("readable before the command still is afterwards, in the pass or in the")
    add("`.orig` copies `edge pass recover` keeps); no output is left truncated and no")
    add("temporary `.<name>.<pid>-<token>.tmp` file is left behind; after a crash or a")
    add("full disk, rerunning the command (or `edge pass recover`) gives the clean result.")
    add("")
    add("The cases are `tests/faults/` (`make test` runs its quick part; `pytest -m slow")
    add("tests/faults` the rest).  This page is written by `tools/fault_matrix.py`"
        + (" --quick" if quick else "") + ", which runs them")
    add("and tallies every case's verdict.")
    add("")
    add("## Verdicts")
    add("")
    add("| verdict | meaning |")
    add("|---|---|")
    meaning = {
        "clean error": "status 1 (or documented) with one `edge: error:` line, the last on stderr",
        "identical": "status 0 and the clean run's answer (output, index tables, pass content)",
        "traceback": "a Python traceback reached the user",
        "internal error": "`edge: internal error` (status 70): an unexpected exception",
        "hang": "no answer within the timeout (30-120 s)",
        "silent wrong": "status 0 but another answer than on the undamaged input",
        "lost frames": "a committed frame (bytes, CRC, time) is no longer readable",
        "debris": "a stray temporary, or an output that is truncated or differs from the clean run's",
        "bad exit": "an undocumented status (2, killed by a signal, ...)",
        "unclear error": "a failure without its single `edge: error:` line, or one that does not say why",
        "no resume": "rerun after a crash or a full disk, the command fails instead of resuming",
    }
    for v in (*GOOD, *DEFECTS):
        add(f"| {v} | {meaning[v]} |")
    add("")
    add("## Totals")
    add("")
    n = len(records)
    slow = sum(1 for r in records if r.get("slow"))
    add(f"{n} cases ({n - slow} in the default suite, {slow} in the slow one), "
        f"{datetime.date.today().isoformat()}.")
    add("")
    add("| verdict | cases |")
    add("|---|---|")
    for v in (*GOOD, *DEFECTS):
        add(f"| {v} | {totals.get(v, 0)} |")
    defects = sum(totals.get(v, 0) for v in DEFECTS)
    add(f"| **defects** | **{defects}** |")
    add("")
    add("The suite passes only when tracebacks, internal errors, silent wrong results,")
    add("lost committed frames and hangs (and the other defects) are all 0"
        + (": it does." if defects == 0 else f": {defects} defects remain (listed below)."))
    add("")
    add("## The matrix")
    add("")
    add("Each cell: cases tried, then the verdicts (`same` = identical, `err` = clean error,")
    add("defects in bold).")
    add("")
    add("| command | " + " | ".join(FAULTS) + " |")
    add("|---|" + "---|" * len(FAULTS))
    for c in rows:
        cols = []
        for f in FAULTS:
            cnt = cells.get((c, f))
            if not cnt:
                cols.append("")
                continue
            parts = [f"{cnt[v]} {SHORT.get(v, v)}" for v in GOOD if cnt.get(v)]
            parts += [f"**{cnt[v]} {v}**" for v in DEFECTS if cnt.get(v)]
            cols.append(f"{sum(cnt.values())}: " + ", ".join(parts))
        add(f"| `edge {c}` | " + " | ".join(cols) + " |")
    add("")
    add("## Defects found")
    add("")
    groups = collections.defaultdict(list)
    for r in records:
        if r["verdict"] in DEFECTS:
            groups[(r["command"], r["fault"], r["verdict"])].append(r)
    if not groups:
        add("None.")
    for (c, f, v), rs in sorted(groups.items(), key=lambda kv: (ROW_ORDER.index(kv[0][0])
                                                                 if kv[0][0] in ROW_ORDER else 99, kv[0])):
        ex = rs[0]
        add(f"- **`edge {c}`, {f}: {v}** ({len(rs)} case(s)). Example: `{ex['case']}` -> "
            f"{ex['detail'][:400]}")
    add("")
    add(f"(pytest exit status of this run: {pytest_status}.)")
    add("")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="only the default suite's cases")
    ap.add_argument("--jobs", type=int, default=1, help="pytest-xdist workers (default 1)")
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "RELIABILITY.md")
    ap.add_argument("--log", type=Path, help="keep the verdict log here (JSON lines)")
    ap.add_argument("--from-log", type=Path, help="render an existing log instead of running the suite")
    ap.add_argument("pytest_args", nargs="*", help="more pytest arguments (after --)")
    args = ap.parse_args(argv)
    status = 0
    if args.from_log:
        log = args.from_log
    else:
        log = args.log or Path(tempfile.mkstemp(prefix="edge-faults-", suffix=".jsonl")[1])
        log.write_text("")
        status = run_suite(log, args.quick, args.jobs, args.pytest_args)
    records = [json.loads(ln) for ln in log.read_text().splitlines() if ln.strip()]
    text = render(records, args.quick, status)
    sys.path.insert(0, str(REPO))
    from edge.atomic import write_text

    write_text(args.out, text)
    defects = sum(1 for r in records if r["verdict"] in DEFECTS)
    print(f"{len(records)} cases, {defects} defects; wrote {args.out}")
    return 0 if defects == 0 and status == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
