"""Corruption fuzzing: random byte flips and truncations of every file a command reads.

For each file of ``matrix.TARGETS`` (a pass's ``pass.sqlite``, its ``-wal``,
``frames.mjpeg`` and ``thumbs.bin``; the index; the model and its manifest;
the vocabulary) Hypothesis draws damages; each damage is applied to a fresh
copy and every command that reads the file runs on it.  Each run must end in
a clean error or give the clean run's answer, keep every frame that was
readable before it, and leave no debris.  The default suite tries
``QUICK_EXAMPLES`` damage per (file, fault), each (file, command) pair under
one of the two faults; the slow one ``SLOW_EXAMPLES`` per (file, fault) with
every command (about 780 command runs in all).
"""

from __future__ import annotations

import itertools
import zlib

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from faults import harness as h
from faults.matrix import TARGETS, commands_reading, run_case, target_file

QUICK_EXAMPLES = 1
SLOW_EXAMPLES = 7

FLIPS = st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(1, 255)),
                 min_size=1, max_size=6)
CUT = st.floats(0, 1, exclude_max=True)


def _fuzz(world, ref_root, tmp_path, target, fault, examples, slow):
    findings = h.Findings(slow=slow)
    counter = itertools.count()
    pairs = commands_reading(target)
    assert pairs, target
    if not slow:  # the default suite: each (file, command) pair once, under one of the two faults
        parity = ("byte flip", "truncation").index(fault)
        pairs = [p for k, p in enumerate(pairs) if (k + parity) % 2 == 0] or pairs[:1]
    # Hypothesis starts from its simplest value (byte 0, a cut to 0 bytes); a fixed shift per
    # (file, fault) moves the default suite's few examples to other places of each file
    # (the slow suite starts from them)
    shift = 0.0 if slow else (zlib.crc32(f"{target}/{fault}".encode()) % 997) / 997

    def damage_with(value):
        def damage(paths):
            path = target_file(paths, target)
            if fault == "byte flip":
                return h.flip_bytes(path, [((f + shift) % 1.0, m) for f, m in value])
            return h.truncate_file(path, (value + shift) % 1.0)
        return damage

    @settings(max_examples=examples, deadline=None, derandomize=True, database=None,
              phases=[Phase.explicit, Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(value=FLIPS if fault == "byte flip" else CUT)
    def one_damage(value):
        n = next(counter)
        for name, subject in pairs:
            case_dir = tmp_path / f"e{n}-{name.replace(' ', '_')}-{subject.replace(' ', '_')}"
            verdict, detail, case = run_case(world, name, subject, case_dir, damage_with(value),
                                             ref_root)
            findings.add(name, fault, verdict, detail, case)

    one_damage()
    findings.check()


@pytest.mark.parametrize("fault", ["byte flip", "truncation"])
@pytest.mark.parametrize("target", list(TARGETS))
def test_damaged_file(world, ref_root, tmp_path, target, fault):
    _fuzz(world, ref_root, tmp_path, target, fault, QUICK_EXAMPLES, slow=False)


@pytest.mark.slow
@pytest.mark.parametrize("fault", ["byte flip", "truncation"])
@pytest.mark.parametrize("target", list(TARGETS))
def test_damaged_file_many(world, ref_root, tmp_path, target, fault):
    _fuzz(world, ref_root, tmp_path, target, fault, SLOW_EXAMPLES, slow=True)


def test_undamaged_inputs_give_the_reference(world, ref_root, tmp_path):
    """The harness itself: every command on an undamaged copy is 'identical' to its reference."""
    problems = []
    seen = set()
    for target in TARGETS:
        for name, subject in commands_reading(target):
            if (name, subject) in seen:
                continue
            seen.add((name, subject))
            verdict, detail, case = run_case(world, name, subject,
                                             tmp_path / f"{name}-{subject}".replace(" ", "_"),
                                             None, ref_root)
            # a clean error here means the command fails on clean input too (as its reference did)
            if verdict not in h.GOOD:
                problems.append(f"[{verdict}] {case}: {detail}")
    assert not problems, "\n".join(problems)
