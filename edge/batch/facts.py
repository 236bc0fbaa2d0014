"""What a batch worker runs, and the client's check that every worker runs what it runs.

Before a client submits work to a cluster it gathers :func:`worker_facts`
from every worker (``Client.run``) and compares them with its own
(:func:`check_workers`).  A worker is refused, before any task runs, when

- its ``edge`` differs: the version, or the hash of the package's code and
  data files (:func:`code_fingerprint`; an edited checkout has the same
  version but not the same code);
- a module the work needs cannot be imported there (:data:`BUILD_MODULES`);
- a file the work reads (a model, a vocabulary) is missing there or has other
  bytes (sha256);
- it cannot read the probe the client wrote into the shared cache folder
  (the folder is not shared, or is another folder of the same name).

Library versions that differ (NumPy, OpenCV, onnxruntime, ...) are reported
as warnings: results then agree to float tolerance, not bit for bit.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import platform
import socket
import sys
from functools import lru_cache
from pathlib import Path

from edge.errors import BatchError

#: Modules every batch task may import (the runtime's).
RUNTIME_MODULES = ("numpy", "cv2", "onnxruntime", "sqlite3")
#: Modules that training vocabularies and building graphs need (the ``build`` extra).
BUILD_MODULES = ("onnx", "sklearn", "scipy")
#: Distributions whose versions are compared (a difference is a warning).
LIBRARIES = ("numpy", "opencv-python-headless", "onnxruntime", "onnx", "scikit-learn", "scipy")
#: File suffixes of the package hashed by :func:`code_fingerprint`.
CODE_SUFFIXES = (".py", ".toml", ".json", ".sql")


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """sha256 (hex) of the ``edge`` package's code and data files, by relative path."""
    import edge

    root = Path(edge.__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.suffix in CODE_SUFFIXES and p.is_file()
                       and "__pycache__" not in p.parts):
        digest.update(str(path.relative_to(root)).encode() + b"\0")
        digest.update(hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()


def file_sha256(path: str | Path) -> str | None:
    """sha256 (hex) of a file's bytes, ``None`` when it cannot be read."""
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
    except OSError:
        return None
    return digest.hexdigest()


def _version(dist: str) -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(dist)
    except PackageNotFoundError:
        return None


def worker_facts(files: tuple[str, ...] = (), probe: str | None = None,
                 modules: tuple[str, ...] = RUNTIME_MODULES + BUILD_MODULES,
                 paths: tuple[str, ...] = ()) -> dict:
    """This process's facts: ``edge`` version and code hash, libraries, files and probe seen.

    ``files``: paths whose sha256 is wanted; ``probe``: a file in the shared
    cache whose text is returned; ``modules``: names checked with
    ``importlib.util.find_spec`` (listed under ``missing`` when absent).
    """
    import edge

    probe_text = None
    if probe:
        try:
            probe_text = Path(probe).read_text()
        except (OSError, UnicodeDecodeError):
            probe_text = None
    return {
        "edge": edge.__version__,
        "code": code_fingerprint(),
        "python": platform.python_version(),
        "executable": sys.executable,
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "libraries": {d: _version(d) for d in LIBRARIES},
        "missing": [m for m in modules if importlib.util.find_spec(m) is None],
        "files": {f: file_sha256(f) for f in files},
        "unseen": [p for p in paths if not os.path.exists(p)],
        "probe": probe_text,
    }


def check_workers(mine: dict, theirs: dict[str, dict], probe_text: str | None = None) -> list[str]:
    """Refuse mismatched workers (:class:`BatchError`); return warnings about library versions.

    ``mine``: :func:`worker_facts` of the client; ``theirs``: worker address
    -> its facts; ``probe_text``: what the client wrote into the shared
    cache's probe (``None``: no probe).
    """
    if not theirs:
        raise BatchError("the Dask scheduler has no workers; start some with "
                         "'dask worker tcp://HOST:8786' and try again")
    problems: list[str] = []
    warnings: list[str] = []
    for address, facts in sorted(theirs.items()):
        where = f"worker {address} ({facts.get('host')}, {facts.get('executable')})"
        if facts.get("edge") != mine["edge"]:
            problems.append(f"{where} runs edge {facts.get('edge')}, this client edge "
                            f"{mine['edge']}: install the same edge on every worker")
        elif facts.get("code") != mine["code"]:
            problems.append(f"{where} runs edge {facts.get('edge')} with other code (hash "
                            f"{str(facts.get('code'))[:12]} against {mine['code'][:12]}): install "
                            "the same checkout on every worker")
        if facts.get("missing"):
            problems.append(f"{where} lacks {', '.join(facts['missing'])}: install "
                            "'edge[build,batch]' there")
        for path, sha in mine["files"].items():
            got = (facts.get("files") or {}).get(path)
            if got is None:
                problems.append(f"{where} cannot read {path}: put it on a path every worker sees")
            elif got != sha:
                problems.append(f"{where} has other bytes at {path} (sha256 {got[:12]} against "
                                f"{sha[:12]}): give every worker the same file")
        if facts.get("unseen"):
            shown = ", ".join(facts["unseen"][:3]) + (" ..." if len(facts["unseen"]) > 3 else "")
            problems.append(f"{where} cannot see {len(facts['unseen'])} of the inputs ({shown}): "
                            "put the passes on a path every worker mounts")
        if probe_text is not None and facts.get("probe") != probe_text:
            problems.append(f"{where} does not see the cache folder this client writes "
                            "(the probe file is missing or differs there): give --cache a folder "
                            "every worker mounts at the same path")
        for dist, version in mine["libraries"].items():
            other = (facts.get("libraries") or {}).get(dist)
            if other != version:
                warnings.append(f"{where} has {dist} {other}, this client {version}: results "
                                "agree to float tolerance, not bit for bit")
    if problems:
        raise BatchError("refusing to run on this cluster before any work: " + "; ".join(problems))
    return warnings
