"""``edge record --camera synthetic`` records the same pass as ``edge synth`` for the same settings."""

from __future__ import annotations

import numpy as np
import pytest

from edge.capture.config import from_dict, synthetic_corridor
from edge.capture.recorder import Recorder
from edge.errors import ConfigError
from edge.passes import open_pass
from edge.synth import generate, true_positions
from edge.synth.devices import synthetic_devices
from edge.synth.site import pass_seed, pass_setup
from edge.synth.world import build_corridor, layout_seed

SEED = 3
LENGTHS = [5.0, 6.0]


def _cfg(tmp_path, route="C2", **synthetic):
    return from_dict({
        "output": {"dir": str(tmp_path / "recorded"), "route": route, "durable": False},
        "camera": {"backend": "synthetic"},
        "wheel": {"backend": "gpio", "pin_factory": "mock"},
        "checks": {"fps": "off"},
        "synthetic": {"length_m": LENGTHS[1], "seed": SEED, **synthetic},
    })


def _record(cfg, tmp_path):
    rec = Recorder(cfg, devices=synthetic_devices(cfg), out=open(tmp_path / "log", "w"))
    (path,) = rec.run()
    return path


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    out = tmp_path_factory.mktemp("world")
    paths = generate(out, corridors=2, passes=1, seed=SEED, lengths=LENGTHS, jobs=1, show_progress=False)
    (c2,) = [p for p in paths if p.stem == "C2_P01"]
    return c2


def _same_frames(a, b):
    assert len(a) == len(b) > 5
    assert all(a.jpeg(i) == b.jpeg(i) for i in range(len(a)))
    assert np.array_equal(a.thumbnails(), b.thumbnails())
    assert np.array_equal(a.times(), b.times()) and np.array_equal(a.wall_times(), b.wall_times())


def test_record_and_synth_give_the_same_pass(world, tmp_path):
    # the world's own wheel error for this pass: then the wheel log is the same too
    error = pass_setup(1, LENGTHS[1], 0, "handheld", SEED).scale_error
    recorded = _record(_cfg(tmp_path, wheel_scale_error=error), tmp_path)
    with open_pass(world) as a, open_pass(recorded) as b:
        _same_frames(a, b)
        (ta, ka), (tb, kb) = a.wheel(), b.wheel()
        assert np.array_equal(ka, kb) and np.array_equal(ta, tb)  # edge by edge, through the GPIO decoder
        assert np.array_equal(a.positions(), b.positions())
        assert a.meta["synthetic"]["lighting"] == b.meta["synthetic"]["lighting"]
        assert b.meta["synthetic"]["world_pass"] == "C2_P01"
    assert np.array_equal(true_positions(world), true_positions(recorded))


def test_default_wheel_is_calibrated_but_the_frames_are_the_worlds(world, tmp_path):
    recorded = _record(_cfg(tmp_path), tmp_path)
    with open_pass(world) as a, open_pass(recorded) as b:
        _same_frames(a, b)
        assert b.meta["synthetic"]["wheel_scale_error"] == 0.0
        assert a.meta["synthetic"]["wheel_scale_error"] != 0.0
    assert np.array_equal(true_positions(world), true_positions(recorded))


def test_route_c2_walks_the_worlds_c2(tmp_path):
    devices = synthetic_devices(_cfg(tmp_path, route="C2"))
    spec = devices.camera.scene.spec
    assert spec.route == "C2" and spec.index == 1
    assert repr(spec) == repr(build_corridor(1, LENGTHS[1], SEED))
    assert devices.meta["synthetic"]["corridor"] == 2
    assert synthetic_devices(_cfg(tmp_path, route="R1")).camera.scene.spec.route == "C1"
    assert synthetic_devices(_cfg(tmp_path, route="north", corridor=3)).camera.scene.spec.route == "C3"
    assert synthetic_corridor(_cfg(tmp_path, route="C2", corridor=2)) == 2


def test_a_corridor_contradicting_the_route_is_refused(tmp_path):
    with pytest.raises(ConfigError, match=r"corridor = 3 but \[output\] route = 'C2'"):
        _cfg(tmp_path, route="C2", corridor=3)


def test_cli_route_c2_records_the_worlds_c2(tmp_path, capsys):
    from edge.cli import main

    cfg = tmp_path / "record.toml"
    cfg.write_text(f'[output]\ndir = "{tmp_path / "p"}"\ndurable = false\n[camera]\nbackend = "synthetic"\n'
                   '[wheel]\nbackend = "gpio"\npin_factory = "mock"\n[checks]\nfps = "off"\n'
                   '[synthetic]\nlength_m = 4.0\n')
    assert main(["record", "-c", str(cfg), "--route", "C2"]) == 0
    (line,) = capsys.readouterr().out.split()
    meta = open_pass(line).meta
    assert meta["route"] == "C2" and meta["synthetic"]["world_route"] == "C2"


def test_pass_noise_is_the_passs_stream_not_the_layouts(tmp_path):
    devices = synthetic_devices(_cfg(tmp_path))
    seq = devices.camera.rng.bit_generator.seed_seq
    assert list(seq.entropy) == list(pass_seed(SEED, 1, 0).entropy)
    assert list(seq.entropy) != list(layout_seed(SEED, 1).entropy)
    # exactly where pass_setup leaves it, before the first frame
    fresh = pass_setup(1, LENGTHS[1], 0, "handheld", SEED).rng
    assert devices.camera.rng.bit_generator.state == fresh.bit_generator.state
    layout = np.random.default_rng(layout_seed(SEED, 1)).random(64)
    assert not np.isin(devices.camera.rng.random(64), layout).any()


def test_recorder_alone_does_not_build_the_synthetic_world(tmp_path):
    with pytest.raises(ConfigError, match="edge.synth.devices.synthetic_devices"):
        Recorder(_cfg(tmp_path), out=open(tmp_path / "log", "w"))
