"""``make pi-check``: edge installed and run on emulated Raspberry Pi OS roots (Debian arm64).

Needs root, binfmt_misc, qemu-user-static (aarch64, flag F) and debootstrap;
the last two are installed with apt where missing.  For each suite
(bookworm, Python 3.11; trixie, Python 3.13) it makes or reuses a root under
``WORK/roots``, installs edge there with ``tools/install_device.py`` as on a
Pi, verifies the installed systemd units, runs ``edge doctor`` and the
device tests, and replays the first ``--frames`` frames of a held-out pass
against a model and index built on this (x86) host, comparing every frame's
best match and the encodings with the same replay on the host.  Progress
goes to standard output, each step with its elapsed time; everything found
to ``WORK/results.json``, the commands' output to ``WORK/logs``.  A failure
ends as one ``pi-check: error: ...`` line naming what to do (status 1);
a suite that fails is reported and the next one still runs.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from pi_check import host
from pi_check.rootfs import DEFAULT_CPU, SUITES
from pi_check.steps import PiCheckError, fail, one_line, say, step

CHECKOUT = Path(__file__).resolve().parent.parent.parent
FRAMES_SCRIPT = Path(__file__).resolve().parent / "frames.py"


def parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="pi-check", description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=Path("work/pi-check"),
                        help="where roots, logs and results are kept (default work/pi-check)")
    parser.add_argument("--suites", default=",".join(SUITES),
                        help=f"Debian suites to check, comma-separated (default {','.join(SUITES)})")
    parser.add_argument("--frames", type=int, default=20,
                        help="frames of the held-out pass to replay (default 20; about 5 s each "
                             "under emulation)")
    parser.add_argument("--cpu", default=DEFAULT_CPU,
                        help=f"the CPU qemu emulates (default {DEFAULT_CPU}, a Raspberry Pi 4; "
                             "cortex-a76 is a Pi 5, cortex-a53 a Pi 3)")
    parser.add_argument("--rebuild", action="store_true", help="make the roots again")
    args = parser.parse_args(argv)
    args.suites = [s.strip() for s in args.suites.split(",") if s.strip()]
    unknown = [s for s in args.suites if s not in SUITES]
    if unknown:
        parser.error(f"unknown suite {unknown[0]!r}; choose from {', '.join(SUITES)}")
    if args.frames < 1:
        parser.error("--frames must be at least 1")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    try:
        return run(args)
    except PiCheckError as exc:
        return fail(str(exc))
    except KeyboardInterrupt:
        return fail("interrupted; run 'make pi-check' again (finished roots are kept)")


def run(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    work = args.work.resolve()
    roots, logs = work / "roots", work / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    timings: dict = {}
    results: dict = {"started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                     "frames": args.frames, "cpu": args.cpu, "suites": {}, "timings_s": timings}

    with step("host: root, binfmt_misc, qemu-user-static, debootstrap", timings) as out:
        out.extend(host.prepare())
    if args.rebuild:
        for suite in args.suites:
            (roots / f"{suite}.json").unlink(missing_ok=True)

    with step("host: synthetic world, SF_GABOR vocabulary, HA model and index (x86)", timings) as out:
        from pi_check import fixture

        fix = fixture.build(work / "host")
        out.append(f"held out {fix.pass_path.stem}, K={fixture.K}, "
                   f"indexed {', '.join(fix.trained_on)}")
    host_replay = work / "replays" / "host"
    with step(f"host: replay of {args.frames} frames of {fix.pass_path.stem}", timings) as out:
        r = subprocess.run([sys.executable, str(FRAMES_SCRIPT), "--pass", str(fix.pass_path),
                            "--model", str(fix.model), "--index", str(fix.index),
                            "--frames", str(args.frames), "--out", str(host_replay),
                            "--descriptors", str(fix.descriptors)],
                           env=dict(os.environ, OMP_NUM_THREADS="1"), capture_output=True, text=True)
        if r.returncode != 0:
            raise PiCheckError(f"the host's replay failed: {(r.stderr or r.stdout).strip()[-300:]}")
        out.append(r.stdout.strip())

    from pi_check.suite import check_suite

    failed = []
    for suite in args.suites:
        try:
            results["suites"][suite] = check_suite(suite, roots, logs, CHECKOUT, fix, host_replay,
                                                   args.frames, timings, args.cpu)
            results["suites"][suite]["ok"] = True
        except PiCheckError as exc:
            failed.append(suite)
            found = getattr(exc, "result", None) or {"suite": suite}
            results["suites"][suite] = {**found, "ok": False, "error": str(exc)}
            fail(f"{suite}: {exc}")
        write(work, results, start)

    results = write(work, results, start)
    summary(results)
    if failed:
        return fail(f"{', '.join(failed)} did not pass (above; logs in {logs}); "
                    f"results in {work / 'results.json'}")
    return 0


def write(work: Path, results: dict, start: float) -> dict:
    results["wall_s"] = round(time.perf_counter() - start, 1)
    tmp = work / "results.json.tmp"
    tmp.write_text(json.dumps(results, indent=1) + "\n")
    os.replace(tmp, work / "results.json")
    return results


def summary(results: dict) -> None:
    print()
    say(f"pi-check finished in {results['wall_s']:.0f} s; results in results.json")
    for suite, r in results["suites"].items():
        if "replay" not in r:
            print(f"  {suite}: FAILED: {one_line(r.get('error', ''))}")
            continue
        if not r.get("ok"):
            print(f"  {suite}: FAILED: {one_line(r.get('error', ''))}")
        rp, t = r["replay"], r["tests"]
        print(f"  {suite} ({r['os']}, Python {r['python']}, {r['cpu']}, root {r['root']}): "
              f"units {r['units']['where']}, clean; device tests {t['passed']} passed, "
              f"{t['failed'] + t['errors']} failed, {t['skipped']} skipped in {t['seconds']:.0f} s; "
              f"replay of {rp['frames']} frames: "
              f"best match identical on {rp['same_best_match_frames']}/{rp['frames']}, "
              f"encodings max abs diff {rp['encodings_max_abs_diff']:.3g} (descriptors "
              f"{rp.get('descriptors_max_abs_diff', float('nan')):.3g}), filtered position "
              f"max diff {rp['filtered_position_max_diff_m']:.3g} m")
