"""Crash injection: SIGKILL at seeded random moments of edge record, index add, pass recover, synth.

After each kill the command is resumed (rerun) or the pass recovered, and the
result must equal a clean run's:

- ``edge record`` (mock camera and mock wheel): every frame committed before
  the kill (read from the files, without edge) is in the pass after
  ``edge pass recover``, with the same bytes and times, and with the bytes the
  same mock camera gives in the clean recording; a second recover changes
  nothing;
- ``edge index add``: rerun, the index's tables (without timing columns)
  equal a clean run's; ``edge index info`` and ``edge index verify`` on the
  killed index answer or fail cleanly;
- ``edge pass recover`` of an interrupted pass: rerun, the pass equals the
  clean recovery's, and no committed frame is lost;
- ``edge synth``: rerun, every pass and ``site.json`` equal a clean run's.

Two moments per command in the default suite, 14 more per command (56) under
``-m slow``.
"""

from __future__ import annotations

import json
import os
import random
import signal
import time

import pytest

from faults import harness as h
from faults.matrix import raw_pass_state
from faults.world import SYNTH_ARGS, record_config

QUICK_SEEDS = range(2)
SLOW_SEEDS = range(2, 16)

CRASHED = ("record", "index add", "pass recover", "synth")


def _kill_at(args, delay: float, cwd=None) -> tuple[int | None, str]:
    proc = h.spawn_edge(args, cwd=cwd)
    try:
        proc.wait(timeout=delay)
    except Exception:  # noqa: BLE001 - still running: the moment has come
        pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except OSError:
        pass
    _out, err = proc.communicate(timeout=h.TIMEOUT)
    return proc.returncode, err


def _status_ok(out: h.Outcome, documented=(), resume=False) -> tuple[str, str]:
    """The verdict of a command's status alone; with ``resume`` a clean error is a failed resume."""
    verdict, detail = h.status_verdict(out, documented)
    if verdict is None:
        return h.IDENTICAL, ""
    if resume and verdict == h.CLEAN_ERROR:
        return h.NO_RESUME, f"status {out.returncode}: {out.error_line()[:200]}"
    return verdict, detail


def _clean(world, key, make):
    if key not in world.references:
        world.references[key] = make()
    return world.references[key]


# --------------------------------------------------------------------------- edge record

def crash_record(world, tmp_path, seed) -> list[tuple[str, str, str, str]]:
    rng = random.Random(f"record-{seed}")
    out_dir = tmp_path / "rec"
    out_dir.mkdir()
    cfg = tmp_path / "record.toml"
    cfg.write_text(record_config(out_dir, durable=bool(seed % 2 == 0)))
    delay = rng.uniform(0.2, 3.0)
    _kill_at(["record", "-c", cfg, "--seconds", "60"], delay)
    case = f"edge record -c record.toml (mock camera), SIGKILL after {delay:.2f} s"
    found = sorted(out_dir.glob("*.pass"))
    results = []
    if not found:
        return [("record", h.IDENTICAL, "killed before the pass existed", case)]
    path = found[0]
    committed = h.committed_frames(path)
    before = h.snapshot_files(path)
    case += f" ({len(committed)} frames committed)"
    info = h.run_edge(["pass", "info", "--json", path])
    results.append(("pass info", *_status_ok(info), case + "; edge pass info on the killed pass"))
    rec = h.run_edge(["pass", "recover", path])
    verdicts = [_status_ok(rec, (3,), resume=bool(committed))]
    lost = h.lost_frames(committed, path, before)
    if lost:
        verdicts.append((h.LOST_FRAMES, f"{len(lost)} of {len(committed)} committed frames lost "
                                        f"after recover (first t_mono {lost[0].t_mono})"))
    after = h.committed_frames(path)
    if committed and rec.returncode == 0 and [(f.t_mono, f.jpeg_sha) for f in after] != [
            (f.t_mono, f.jpeg_sha) for f in committed]:
        verdicts.append((h.SILENT_WRONG, f"recover kept {len(after)} frames, {len(committed)} were "
                                         "committed (or their bytes/times changed)"))
    clean = world.frames["wal pass"]  # the same mock camera, killed after 20 frames
    for i, (f, g) in enumerate(zip(after, clean, strict=False)):  # shorter: judged above
        if f.jpeg_sha != g.jpeg_sha:
            verdicts.append((h.SILENT_WRONG, f"frame {i}'s bytes differ from the clean recording's"))
            break
    if rec.returncode == 0:
        state = raw_pass_state(path)
        again = h.run_edge(["pass", "recover", path])
        verdicts.append(_status_ok(again))
        if again.returncode == 0 and raw_pass_state(path) != state:
            verdicts.append((h.SILENT_WRONG, "a second edge pass recover changed the pass"))
    stray = h.stray_temporaries(tmp_path)
    if stray:
        verdicts.append((h.DEBRIS, f"stray temporaries: {stray[0].name}"))
    results.append(("record", *h.worst(*verdicts), case + "; then edge pass recover"))
    return results


# --------------------------------------------------------------------------- edge index add

def _index_add_args(d):
    return ["index", "add", "--index", d / "index.sqlite", "--model", d / "model.onnx", d / "site/passes/C1"]


def _index_clean(world, tmp_root):
    def make():
        d = tmp_root / "clean-index-add"
        d.mkdir()
        world.stage(d, ["passes", "model"])
        t0 = time.monotonic()
        out = h.run_edge(_index_add_args(d), cwd=d)
        assert out.returncode == 0, out.stderr
        return h.index_dump(d / "index.sqlite", d), time.monotonic() - t0
    return _clean(world, "crash:index add", make)


def crash_index_add(world, tmp_path, seed, ref_root):
    clean, seconds = _index_clean(world, ref_root)
    rng = random.Random(f"index-{seed}")
    d = tmp_path / "w"
    d.mkdir()
    world.stage(d, ["passes", "model"])
    resume = seed % 3 == 2  # sometimes the index already holds the first pass
    if resume:
        first = h.run_edge(["index", "add", "--index", d / "index.sqlite", "--model", d / "model.onnx",
                            d / "site/passes/C1/C1_P01.pass"], cwd=d)
        assert first.returncode == 0, first.stderr
    delay = rng.uniform(0.2, seconds * 1.1)
    _kill_at(_index_add_args(d), delay, cwd=d)
    case = (f"edge index add --index index.sqlite --model model.onnx site/passes/C1"
            f"{' (C1_P01 already indexed)' if resume else ''}, SIGKILL after {delay:.2f} s")
    results = []
    info = h.run_edge(["index", "info", "--index", d / "index.sqlite"], cwd=d)
    results.append(("index info", *_status_ok(info), case + "; edge index info on the killed index"))
    verify = h.run_edge(["index", "verify", "--index", d / "index.sqlite"], cwd=d)
    results.append(("index verify", *_status_ok(verify), case + "; edge index verify on the killed index"))
    again = h.run_edge(_index_add_args(d), cwd=d)
    verdicts = [_status_ok(again, resume=True)]
    if again.returncode == 0:
        dump = h.index_dump(d / "index.sqlite", d)
        if dump != clean:
            verdicts.append((h.SILENT_WRONG, "after the rerun the index differs from a clean run's: "
                             + h._difference(dump, clean)))
    stray = h.stray_temporaries(d)
    if stray:
        verdicts.append((h.DEBRIS, f"stray temporaries: {stray[0].name}"))
    results.append(("index add", *h.worst(*verdicts), case + "; then rerun"))
    return results


# --------------------------------------------------------------------------- edge pass recover

def _recover_clean(world, tmp_root):
    def make():
        d = tmp_root / "clean-recover"
        d.mkdir()
        p = world.stage(d, ["wal pass"])["wal pass"]
        t0 = time.monotonic()
        out = h.run_edge(["pass", "recover", p])
        assert out.returncode == 0, out.stderr
        return raw_pass_state(p), time.monotonic() - t0
    return _clean(world, "crash:pass recover", make)


def crash_recover(world, tmp_path, seed, ref_root):
    clean, seconds = _recover_clean(world, ref_root)
    rng = random.Random(f"recover-{seed}")
    p = world.stage(tmp_path, ["wal pass"])["wal pass"]
    keep = h.frames_to_keep(world.frames["wal pass"], p)
    before = h.snapshot_files(p)
    delay = rng.uniform(0.05, seconds * 1.1)
    _kill_at(["pass", "recover", p], delay)
    case = f"edge pass recover rec/interrupted.pass, SIGKILL after {delay:.2f} s"
    lost = h.lost_frames(keep, p, before)
    verdicts = []
    if lost:
        verdicts.append((h.LOST_FRAMES, f"{len(lost)} committed frames unreadable right after the kill"))
    again = h.run_edge(["pass", "recover", p])
    verdicts.append(_status_ok(again, resume=True))
    if again.returncode == 0:
        state = raw_pass_state(p)
        if state != clean:
            verdicts.append((h.SILENT_WRONG, "after the rerun the pass differs from a clean recovery: "
                             + h._difference(state, clean)))
    lost = h.lost_frames(keep, p, before)
    if lost:
        verdicts.append((h.LOST_FRAMES, f"{len(lost)} of {len(keep)} committed frames lost"))
    stray = h.stray_temporaries(tmp_path)
    if stray:
        verdicts.append((h.DEBRIS, f"stray temporaries: {stray[0].name}"))
    return [("pass recover", *h.worst(*verdicts), case + "; then rerun")]


# --------------------------------------------------------------------------- edge synth

def _drop_timings(x):
    if isinstance(x, dict):
        return {k: _drop_timings(v) for k, v in x.items() if k not in ("seconds", "last_run")}
    if isinstance(x, list):
        return [_drop_timings(v) for v in x]
    return x


def _synth_state(out_dir):
    passes = {p.name: raw_pass_state(p, ignore=("created_wall",))
              for p in sorted((out_dir / "passes").rglob("*.pass"))}
    extra = {str(p.relative_to(out_dir)): h.tree_digest(p) for p in sorted(out_dir.rglob("*.npy"))}
    site = None
    if (out_dir / "site.json").is_file():
        site = _drop_timings(json.loads((out_dir / "site.json").read_text().replace(str(out_dir), "<OUT>")))
    return {"passes": passes, "npy": extra, "site.json": site}


def _synth_clean(world, tmp_root):
    def make():
        d = tmp_root / "clean-synth" / "site"
        t0 = time.monotonic()
        out = h.run_edge(["synth", "--out", d, *SYNTH_ARGS], timeout=120)
        assert out.returncode == 0, out.stderr
        return _synth_state(d), time.monotonic() - t0
    return _clean(world, "crash:synth", make)


def crash_synth(world, tmp_path, seed, ref_root):
    clean, seconds = _synth_clean(world, ref_root)
    rng = random.Random(f"synth-{seed}")
    d = tmp_path / "site"
    delay = rng.uniform(0.2, seconds * 1.1)
    _kill_at(["synth", "--out", d, *SYNTH_ARGS], delay)
    case = f"edge synth --out site {' '.join(SYNTH_ARGS)}, SIGKILL after {delay:.2f} s"
    again = h.run_edge(["synth", "--out", d, *SYNTH_ARGS], timeout=120)
    verdicts = [_status_ok(again, resume=True)]
    if again.returncode == 0:
        state = _synth_state(d)
        if state != clean:
            verdicts.append((h.SILENT_WRONG, "after the rerun the site differs from a clean run's: "
                             + h._difference(state, clean)))
    stray = h.stray_temporaries(tmp_path)
    if stray:
        verdicts.append((h.DEBRIS, f"stray temporaries: {stray[0].relative_to(tmp_path)}"))
    return [("synth", *h.worst(*verdicts), case + "; then rerun")]


RUNNERS = {"record": crash_record, "index add": crash_index_add, "pass recover": crash_recover,
           "synth": crash_synth}


def _run(world, ref_root, tmp_path, command, seed, slow):
    findings = h.Findings(slow=slow)
    runner = RUNNERS[command]
    args = (world, tmp_path, seed) if command == "record" else (world, tmp_path, seed, ref_root)
    for name, verdict, detail, case in runner(*args):
        findings.add(name, "SIGKILL", verdict, detail, case)
    findings.check()


@pytest.mark.parametrize("seed", QUICK_SEEDS)
@pytest.mark.parametrize("command", CRASHED)
def test_sigkill(world, ref_root, tmp_path, command, seed):
    _run(world, ref_root, tmp_path, command, seed, slow=False)


@pytest.mark.slow
@pytest.mark.parametrize("seed", SLOW_SEEDS)
@pytest.mark.parametrize("command", CRASHED)
def test_sigkill_many(world, ref_root, tmp_path, command, seed):
    _run(world, ref_root, tmp_path, command, seed, slow=True)
