"""The fault matrix as data: which commands read which files, and how to judge one case.

``COMMANDS`` maps a command's name (a row of docs/RELIABILITY.md) to its
arguments, with placeholders for what it reads (``{pass}``, ``{index}``,
``{model}``, ``{vocab}``) and writes (``{out}``), and to how its answer is
compared with the clean run's.  ``TARGETS`` are the files the corruption
cases damage; each is read by the commands whose placeholders name its
owner.  ``FAULTS`` are the columns.  ``run_case`` stages a fresh copy of what
a command needs, applies a damage, runs the command and returns its verdict
after all the checks (status and messages, answer, debris, committed frames).
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from collections.abc import Callable
from pathlib import Path

from faults import harness as h

#: Columns of the matrix.
FAULTS = ("SIGKILL", "byte flip", "truncation", "disk full", "read-only", "not a directory")


@dataclasses.dataclass(frozen=True)
class Command:
    argv: tuple[str, ...]
    answer: str  # how the result is compared: json, text, recovered, tree, replay, jsonl, index, file
    subjects: tuple[str, ...] = ("pass",)  # which passes {pass} may be
    documented: tuple[int, ...] = ()  # exit statuses other than 0 and 1 the command documents
    timeout: float = 30.0
    slow_only: bool = False  # run only in the slow suite (costly per case)

    def keys(self) -> list[str]:
        text = " ".join(self.argv)
        return [k for k, ph in (("pass", "{pass}"), ("index", "{index}"), ("model", "{model}"),
                                ("vocab", "{vocab}"), ("passes", "{passes}")) if ph in text]


COMMANDS: dict[str, Command] = {
    "pass info": Command(("pass", "info", "--json", "{pass}"), "json", ("pass", "wal pass")),
    "pass validate": Command(("pass", "validate", "{pass}"), "text", ("pass", "wal pass")),
    "pass recover": Command(("pass", "recover", "{pass}"), "recovered", ("pass", "wal pass"),
                            documented=(3,)),
    "pass export": Command(("pass", "export", "{pass}", "--out", "{out}"), "tree", ("pass", "wal pass")),
    "replay": Command(("replay", "{pass}", "--index", "{index}", "--model", "{model}", "--no-filter",
                       "--json"), "replay"),
    "localize": Command(("localize", "--camera", "{pass}", "--index", "{index}", "--model", "{model}",
                         "--no-filter"), "jsonl", ("pass", "wal pass")),
    "index add": Command(("index", "add", "--index", "{index}", "--model", "{model}", "{pass}"), "index"),
    "index info": Command(("index", "info", "--index", "{index}"), "text"),
    "index verify": Command(("index", "verify", "--index", "{index}"), "text"),
    "graph info": Command(("graph", "info", "{model}"), "text"),
    "vocab info": Command(("vocab", "info", "{vocab}"), "text"),
    "graph build": Command(("graph", "build", "--method", "sf_gabor", "--encoding", "ha", "--vocab",
                            "{vocab}", "--out", "{out}.onnx"), "file"),
}

#: Files that corruption cases damage: name -> (owner key, file inside/beside it).
TARGETS: dict[str, tuple[str, str]] = {
    "pass/pass.sqlite": ("pass", "pass.sqlite"),
    "pass/frames.mjpeg": ("pass", "frames.mjpeg"),
    "pass/thumbs.bin": ("pass", "thumbs.bin"),
    "wal pass/pass.sqlite": ("wal pass", "pass.sqlite"),
    "wal pass/pass.sqlite-wal": ("wal pass", "pass.sqlite-wal"),
    "wal pass/frames.mjpeg": ("wal pass", "frames.mjpeg"),
    "wal pass/thumbs.bin": ("wal pass", "thumbs.bin"),
    "index.sqlite": ("index", ""),
    "model.onnx": ("model", ""),
    "model.onnx.json": ("model", ".json"),
    "vocab.npz": ("vocab", ""),
}


def commands_reading(target: str) -> list[tuple[str, str]]:
    """(command, subject pass) pairs that read ``target``."""
    owner, _ = TARGETS[target]
    out = []
    for name, cmd in COMMANDS.items():
        if owner in ("pass", "wal pass"):
            if "pass" in cmd.keys() and owner in cmd.subjects:
                out.append((name, owner))
        elif owner in cmd.keys():
            out.append((name, "pass"))
    return out


def target_file(staged: dict[str, Path], target: str) -> Path:
    owner, name = TARGETS[target]
    base = staged[owner]
    if name.startswith("."):
        return base.with_name(base.name + name)
    return base / name if name else base


# --------------------------------------------------------------------------- answers

_VOLATILE_REPLAY = {"fps", "latency_ms_median", "latency_ms_p90"}


def _nan_safe(x):
    if isinstance(x, float) and math.isnan(x):
        return "NaN"
    if isinstance(x, dict):
        return {k: _nan_safe(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_nan_safe(v) for v in x]
    return x


def _norm(text: str, base: Path) -> str:
    return text.replace(str(base), "<W>")


def raw_pass_state(pass_dir: Path, ignore=()) -> dict | str:
    """A pass's content read without edge: meta (no wall-clock keys but created_wall), frames, ground truth."""
    import shutil
    import sqlite3
    import tempfile

    if not (pass_dir / "pass.sqlite").is_file():
        return "missing"
    with tempfile.TemporaryDirectory(prefix="edge-faults-ps-") as tmp:
        for name in ("pass.sqlite", "pass.sqlite-wal"):
            if (pass_dir / name).is_file():
                shutil.copyfile(pass_dir / name, Path(tmp) / name)
        try:
            conn = sqlite3.connect(Path(tmp) / "pass.sqlite")
            try:
                meta = {k: v for k, v in conn.execute("SELECT key, value FROM meta")
                        if not (k.endswith("_wall") and k != "created_wall") and k not in ignore}
                gt = conn.execute("SELECT idx, position FROM ground_truth ORDER BY idx").fetchall()
                wheel = conn.execute("SELECT count(*) FROM wheel").fetchone()[0]
            finally:
                conn.close()
        except sqlite3.Error as exc:
            return f"unreadable: {exc}"
    frames = [(f.t_mono, f.crc, f.jpeg_sha) for f in h.committed_frames(pass_dir)]
    files = h.tree_digest(pass_dir / "thumbs.bin")
    return {"meta": meta, "frames": frames, "ground_truth": gt, "wheel": wheel, "thumbs": files}


def answer_of(cmd: Command, out: h.Outcome, base: Path, paths: dict[str, Path]):
    """The normalised answer of a finished command (what must equal the clean run's)."""
    kind = cmd.answer
    stdout = _norm(out.stdout, base)
    try:
        if kind == "json":
            return _nan_safe(json.loads(stdout))
        if kind == "replay":
            data = _nan_safe(json.loads(stdout))
            return {k: v for k, v in data.items() if k not in _VOLATILE_REPLAY}
        if kind == "jsonl":
            lines = [json.loads(ln) for ln in stdout.splitlines() if ln.strip()]
            return [_nan_safe({k: v for k, v in d.items() if k != "latency_s"}) for d in lines]
    except (ValueError, AttributeError) as exc:
        return f"unparsable output ({exc}): {stdout[:200]!r}"
    if kind == "text":
        return stdout
    if kind == "recovered":
        return {"stdout": stdout, "state": raw_pass_state(paths["pass"])}
    if kind == "tree":
        return h.tree_digest(paths["out"])
    if kind == "file":
        return h.tree_digest(paths["out"].with_name(paths["out"].name + ".onnx")) | \
            h.tree_digest(paths["out"].with_name(paths["out"].name + ".onnx.json"))
    if kind == "index":
        return h.index_dump(paths["index"], base)
    raise ValueError(kind)


def outputs_of(cmd: Command, paths: dict[str, Path]) -> list[Path]:
    if "{out}" in " ".join(cmd.argv):
        out = paths["out"]
        return [out] if cmd.answer == "tree" else [out.with_name(out.name + ".onnx"),
                                                    out.with_name(out.name + ".onnx.json")]
    return []


def resolve(cmd: Command, paths: dict[str, Path]) -> list[str]:
    out = []
    for a in cmd.argv:
        for key, p in paths.items():
            a = a.replace("{" + key + "}", str(p))
        out.append(a)
    return out


# --------------------------------------------------------------------------- one case

def stage_case(world, case_dir: Path, cmd: Command, subject: str) -> dict[str, Path]:
    keys = [subject if k == "pass" else k for k in cmd.keys()]
    staged = world.stage(case_dir, keys)
    paths = {("pass" if k == subject else k): v for k, v in staged.items()}
    if subject in staged:
        paths[subject] = staged[subject]
    paths["out"] = case_dir / "out"
    return paths


def _run_reference(world, name: str, subject: str, case: Path):
    cmd = COMMANDS[name]
    case.mkdir(parents=True)
    paths = stage_case(world, case, cmd, subject)
    out = h.run_edge(resolve(cmd, paths), cwd=case, timeout=cmd.timeout * 4)
    return out.returncode, answer_of(cmd, out, case, paths), out, case, paths


def reference(world, name: str, subject: str, tmp_root: Path):
    """The clean run's (status, answer) of command ``name`` on ``subject``, computed once.

    With a shared world (pytest-xdist) it is computed once per run, by the first worker
    that needs it (under a lock; the others read it), in the world's shared folder.
    """
    key = (name, subject)
    if key not in world.references:
        slug = f"ref-{re.sub(r'[^a-z0-9]+', '_', name + '_' + subject)}"
        if world.shared is None:
            world.references[key] = _run_reference(world, name, subject, tmp_root / slug)
        else:
            import fcntl
            import pickle

            with open(world.shared / f"{slug}.lock", "w") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
                stored = world.shared / f"{slug}.pickle"
                if stored.is_file():
                    world.references[key] = pickle.loads(stored.read_bytes())
                else:
                    ref = _run_reference(world, name, subject, world.shared / slug)
                    stored.write_bytes(pickle.dumps(ref))
                    world.references[key] = ref
    code, answer, *_ = world.references[key]
    return code, answer


def run_case(world, name: str, subject: str, case_dir: Path, damage: Callable[[dict], str] | None,
             tmp_root: Path) -> tuple[str, str, str]:
    """Stage, damage, run and judge one case; returns (verdict, detail, description of the case)."""
    cmd = COMMANDS[name]
    ref_code, ref_answer = reference(world, name, subject, tmp_root)
    case_dir.mkdir(parents=True)
    paths = stage_case(world, case_dir, cmd, subject)
    what = damage(paths) if damage else "no damage"
    pass_dir = paths.get("pass")
    keep, before = [], {}
    if pass_dir is not None:
        keep = h.frames_to_keep(world.frames[subject], pass_dir)
        before = h.snapshot_files(pass_dir)
    index_before = (h.index_dump(paths["index"]), h.tree_digest(paths["index"])) \
        if "index" in paths and cmd.answer == "index" else None
    argv = resolve(cmd, paths)
    out = h.run_edge(argv, cwd=case_dir, timeout=cmd.timeout)
    case = f"edge {' '.join(_norm(a, case_dir) for a in argv)}  [{what}]"
    verdicts = [h.classify(out, answer_of(cmd, out, case_dir, paths) if out.returncode == 0 else None,
                           (ref_code, ref_answer), cmd.documented)]
    if out.returncode != 0 and not out.timed_out:
        verdicts.append(_failed_outputs(cmd, paths, world.references[(name, subject)][4],
                                        world.references[(name, subject)][3], case_dir,
                                        index_before))
    stray = h.stray_temporaries(case_dir)
    if stray:
        verdicts.append((h.DEBRIS, "stray temporaries: " + ", ".join(
            str(p.relative_to(case_dir)) for p in stray[:3])))
    if pass_dir is not None:
        lost = h.lost_frames(keep, pass_dir, before)
        if lost:
            verdicts.append((h.LOST_FRAMES, f"{len(lost)} of {len(keep)} readable frames lost "
                                            f"(first at t_mono {lost[0].t_mono})"))
    verdict, detail = h.worst(*verdicts)
    return verdict, detail, case


def _failed_outputs(cmd, paths, ref_paths, ref_case, case_dir, index_before) -> tuple[str, str]:
    """After a failure: outputs are absent or whole (equal to the clean run's); the index sound, or
    byte for byte as it was before the command."""
    for out in outputs_of(cmd, paths):
        mine = h.tree_digest(out)
        ref_out = ref_case / out.relative_to(case_dir)
        theirs = h.tree_digest(ref_out)
        bad = [k for k, v in mine.items() if theirs.get(k) != v]
        if bad:
            return h.DEBRIS, f"failed but left a partial or different output: {out.name}/{bad[0]}"
    if cmd.answer == "index" and index_before is not None and isinstance(index_before[0], dict):
        # a failed write leaves the index sound, or exactly as it was (a file damaged before
        # the command and refused by it stays as damaged as it was, not worse)
        after = h.index_dump(paths["index"])
        unchanged = h.tree_digest(paths["index"]) == index_before[1]
        if not unchanged and (not isinstance(after, dict) or after.get("integrity") != ["ok"]):
            return h.DEBRIS, f"failed, changed the index and left it unreadable: {str(after)[:200]}"
    return h.IDENTICAL, ""


# --------------------------------------------------------------------------- writers

@dataclasses.dataclass(frozen=True)
class Writer:
    """A command that writes an output: ``{dest}`` is where (on the faulty filesystem)."""
    argv: tuple[str, ...]
    output: str  # the output's path relative to {dest}
    kind: str  # file (compare bytes), tree (files compared by bytes), passes, index, record
    inputs: tuple[str, ...] = ()  # world keys read
    existing: tuple[str, ...] = ()  # world keys staged onto the faulty filesystem first (opened for writing)
    timeout: float = 60.0


WRITERS: dict[str, Writer] = {
    "record": Writer(("record", "-c", "{dest}/record.toml", "--seconds", "30"), "rec", "record"),
    "index add": Writer(("index", "add", "--index", "{dest}/index.sqlite", "--model", "{model}",
                         "{passes}"), "index.sqlite", "index", ("model", "passes")),
    "index add (existing index)": Writer(("index", "add", "--index", "{dest}/index.sqlite", "--model",
                                          "{model}", "{passes}"), "index.sqlite", "index",
                                         ("model", "passes"), existing=("index",)),
    "synth": Writer(("synth", "--out", "{dest}/site", "--corridors", "1", "--passes", "2", "--lengths",
                     "3", "--jobs", "1", "--seed", "0"), "site", "passes"),  # about 1.3 MB
    "import": Writer(("import", "sequence", "{images}", "--route", "C1", "--pass-id", "C1_P09",
                      "--out", "{dest}/imp"), "imp", "passes", ("images",)),
    "pass export": Writer(("pass", "export", "{pass}", "--out", "{dest}/exp"), "exp", "tree", ("pass",)),
    "pass recover": Writer(("pass", "recover", "{dest}/rec/interrupted.pass"), "rec/interrupted.pass",
                           "recover", existing=("wal pass",)),
    "vocab train": Writer(("vocab", "train", "--method", "sf_gabor", "--k", "32", "--frames-per-pass", "5",
                           "--descriptors-per-frame", "50", "--iterations", "5", "--exclude", "C1_P03",
                           "--out", "{dest}/v.npz", "{passes}"), "v.npz", "file", ("passes",)),
    "graph build": Writer(("graph", "build", "--method", "sf_gabor", "--encoding", "ha", "--vocab",
                           "{vocab}", "--out", "{dest}/m.onnx"), "m.onnx", "file", ("vocab",)),
    "describe": Writer(("describe", "--method", "sf_gabor", "--save", "{dest}/desc", "{images}/f0.jpg",
                        "{images}/f1.jpg", "{images}/f2.jpg", "{images}/f3.jpg"), "desc", "tree",
                       ("images",)),
}

#: The canonical name of a writer's row in the matrix.
WRITER_ROW = {"index add (existing index)": "index add"}


def writer_argv(w: Writer, inputs: dict[str, Path], dest: Path) -> list[str]:
    paths = {**{k: str(v) for k, v in inputs.items()}, "dest": str(dest)}
    out = []
    for a in w.argv:
        for key, p in paths.items():
            a = a.replace("{" + key + "}", p)
        out.append(a)
    return out
