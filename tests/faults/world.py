"""The small clean world every fault case starts from, built once per test session.

``build_world(root)`` runs the real commands (about 10 s on one core):

- ``edge synth``: one 4 m corridor, three passes of 15-19 frames (208 x 117);
- ``edge vocab train``: 32 SF_GABOR words from C1_P01 and C1_P02;
- ``edge graph build``: the HA model and its manifest;
- ``edge index add``: C1_P01 and C1_P02 in ``index.sqlite`` (C1_P03 is the held-out query);
- ``edge record`` with the mock camera and mock wheel, killed (SIGKILL) mid-run:
  ``rec/interrupted.pass``, an incomplete pass with its ``pass.sqlite-wal``;
- ``images/``: four JPEG frames (for ``edge describe`` and ``edge import sequence``).

Cases never touch these files: they copy what they need (:meth:`World.stage`).
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import signal
import time
from pathlib import Path

from faults.harness import Frame, committed_frames, edge_env, run_edge, spawn_edge

SYNTH_ARGS = ["--corridors", "1", "--passes", "3", "--lengths", "4", "--jobs", "1", "--seed", "0"]
VOCAB_ARGS = ["--method", "sf_gabor", "--k", "32", "--frames-per-pass", "5",
              "--descriptors-per-frame", "50", "--iterations", "5", "--exclude", "C1_P03"]
GRAPH_ARGS = ["--method", "sf_gabor", "--encoding", "ha"]

#: World-relative paths of the things commands read.
PATHS = {
    "passes": "site/passes/C1",
    "pass": "site/passes/C1/C1_P03.pass",  # complete, held out of the vocabulary and the index
    "wal pass": "rec/interrupted.pass",  # incomplete: killed while recording, WAL present
    "index": "index.sqlite",
    "model": "model.onnx",
    "vocab": "vocab.npz",
    "images": "images",
}


def record_config(out_dir: Path, *, durable: bool = True, width: int = 64, height: int = 48) -> str:
    """A TOML configuration of ``edge record``: mock camera (30 fps) and mock GPIO wheel."""
    return (f'[output]\ndir = "{out_dir}"\nroute = "C9"\ndurable = {str(durable).lower()}\n'
            f'[camera]\nbackend = "mock"\nwidth = {width}\nheight = {height}\nfps = 30.0\n'
            '[wheel]\nbackend = "gpio"\npin_factory = "mock"\nmetres_per_tick = 0.1\n'
            '[checks]\nntp = "off"\ndisk = "off"\nfps = "off"\nwheel_idle = "off"\n')


def _ok(out, what):
    if out.returncode != 0:
        raise RuntimeError(f"building the fault world: {what} failed (status {out.returncode}):\n"
                           f"{out.stderr[-2000:]}")
    return out


def kill_recording(config: Path, out_dir: Path, min_frames: int, timeout: float = 60) -> Path:
    """Start ``edge record -c config``, SIGKILL it once ``min_frames`` are committed; its pass."""
    proc = spawn_edge(["record", "-c", config, "--seconds", "120"])
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            found = list(out_dir.glob("*.pass"))
            if found and len(committed_frames(found[0])) >= min_frames:
                break
            if proc.poll() is not None:
                raise RuntimeError(f"edge record ended early: {proc.communicate()[1][-2000:]}")
            time.sleep(0.05)
        else:
            raise RuntimeError("edge record committed no frames in time")
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except OSError:
            pass
        proc.communicate()
    return found[0]


@dataclasses.dataclass
class World:
    root: Path
    frames: dict  # subject ("pass", "wal pass") -> [Frame] of the clean pass
    references: dict = dataclasses.field(default_factory=dict)
    shared: Path | None = None  # where the clean runs of matrix.reference are kept for all workers

    def path(self, key: str) -> Path:
        return self.root / PATHS.get(key, key)

    def stage(self, dest: Path, keys) -> dict[str, Path]:
        """Copy the world's ``keys`` (PATHS keys) to the same relative places under ``dest``."""
        out = {}
        for key in keys:
            rel = PATHS[key]
            src, dst = self.root / rel, dest / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            if src.is_dir():
                if not dst.exists():
                    shutil.copytree(src, dst)
            else:
                shutil.copyfile(src, dst)
                if key == "model":
                    shutil.copyfile(src.with_name(src.name + ".json"), dst.with_name(dst.name + ".json"))
            out[key] = dst
        return out


def build_world(root: Path) -> World:
    from concurrent.futures import ThreadPoolExecutor

    root.mkdir(parents=True, exist_ok=True)
    rec = root / "rec-raw"
    rec.mkdir()
    (root / "record.toml").write_text(record_config(rec))
    with ThreadPoolExecutor(max_workers=1) as pool:
        # the interrupted recording is made meanwhile (the mock camera's frames do not depend
        # on timing): the chain below runs one process at a time
        recording = pool.submit(kill_recording, root / "record.toml", rec, 20)
        _build_chain(root)
        killed = recording.result()
    (root / "rec").mkdir()
    killed.rename(root / PATHS["wal pass"])
    if not (root / PATHS["wal pass"] / "pass.sqlite-wal").is_file():
        raise RuntimeError("the killed recording left no pass.sqlite-wal")
    passes = root / PATHS["passes"]
    images = root / "images"
    images.mkdir()
    p01 = passes / "C1_P01.pass"
    data = (p01 / "frames.mjpeg").read_bytes()
    for k, f in enumerate(committed_frames(p01)[:4]):
        (images / f"f{k}.jpg").write_bytes(data[f.offset:f.offset + f.length])
    frames = {"pass": committed_frames(root / PATHS["pass"]),
              "wal pass": committed_frames(root / PATHS["wal pass"])}
    assert all(frames.values()), frames
    return World(root, frames)


def _build_chain(root: Path) -> None:
    """synth, vocab train, graph build, index add: each needs the one before."""
    _ok(run_edge(["synth", "--out", root / "site", *SYNTH_ARGS], timeout=300), "edge synth")
    passes = root / PATHS["passes"]
    _ok(run_edge(["vocab", "train", *VOCAB_ARGS, "--out", root / "vocab.npz", passes], timeout=300),
        "edge vocab train")
    _ok(run_edge(["graph", "build", *GRAPH_ARGS, "--vocab", root / "vocab.npz",
                  "--out", root / "model.onnx"], timeout=300), "edge graph build")
    _ok(run_edge(["index", "add", "--index", root / "index.sqlite", "--model", root / "model.onnx",
                  passes / "C1_P01.pass", passes / "C1_P02.pass"], timeout=300), "edge index add")


def shared_world(parent: Path) -> World:
    """The world in ``parent/fault-world``, built there by the first process that asks
    (the others wait on a lock, then read it); the clean reference runs are shared too."""
    import fcntl

    root = parent / "fault-world"
    with open(parent / "fault-world.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (root / ".built").is_file():
            shutil.rmtree(root, ignore_errors=True)   # a build that failed half-way
            build_world(root)
            (root / ".built").write_text("")
    frames = {"pass": committed_frames(root / PATHS["pass"]),
              "wal pass": committed_frames(root / PATHS["wal pass"])}
    assert all(frames.values()), frames
    refs = parent / "fault-refs"
    refs.mkdir(exist_ok=True)
    return World(root, frames, shared=refs)


__all__ = ["World", "build_world", "shared_world", "Frame", "edge_env", "PATHS", "record_config", "kill_recording"]
