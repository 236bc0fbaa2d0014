"""The batch options of the command line: --jobs, --scheduler, --cache, --plan; refusals are one line."""

from __future__ import annotations

import json
import socket

import pytest
from test_evaluate_pipeline import _world

from edge.cli import main


def run(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return _world(tmp_path_factory.mktemp("world"), routes=("C1", "C2"), passes=3, frames=10)


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("command", [
    ["evaluate", "--world", "{world}", "--out", "{tmp}/ev", "--methods", "dsift:ha", "--k-ha", "8"],
    ["index", "add", "{world}", "--index", "{tmp}/i.sqlite", "--model", "{tmp}/absent.onnx"],
    ["vocab", "train", "{world}/C1", "--method", "sf_gabor", "--k", "4", "--out", "{tmp}/v.npz"],
])
def test_an_unreachable_scheduler_is_one_error_line(world, tmp_path, capsys, monkeypatch, command):
    from edge.batch import engine

    monkeypatch.setattr(engine, "CONNECT_TIMEOUT_S", 1.0)
    port = _closed_port()
    argv = [a.format(world=world, tmp=tmp_path) for a in command]
    code, out, err = run(capsys, *argv, "--scheduler", f"tcp://127.0.0.1:{port}")
    assert code == 1, (out, err)
    assert f"edge: error: cannot reach the Dask scheduler at tcp://127.0.0.1:{port}" in err
    assert "Traceback" not in err
    assert not (tmp_path / "ev" / "cache").exists() or not any((tmp_path / "ev" / "cache").rglob("*.npy"))
    assert not (tmp_path / "i.sqlite").exists() and not (tmp_path / "v.npz").exists()


@pytest.mark.parametrize("command", [
    ["index", "add", "{world}", "--index", "{tmp}/i.sqlite", "--model", "{tmp}/m.onnx", "--jobs", "0"],
    ["vocab", "train", "{world}/C1", "--method", "sf_gabor", "--k", "4", "--out", "{tmp}/v.npz",
     "--jobs", "0"],
])
def test_jobs_below_one_is_refused(world, tmp_path, capsys, command):
    code, _, err = run(capsys, *[a.format(world=world, tmp=tmp_path) for a in command])
    assert code == 1 and "edge: error: --jobs 0" in err


def test_plan_measures_and_projects_without_running(world, tmp_path, capsys):
    out = tmp_path / "plan"
    code, stdout, err = run(capsys, "evaluate", "--world", world, "--out", out, "--methods",
                            "dsift", "--k-ha", "16", "--k-vlad", "4", "--plan", "--jobs", "2")
    assert code == 0, err
    plan = json.loads((out / "plan.json").read_text())
    assert plan["passes"] == 6 and plan["routes"] == ["C1", "C2"] and plan["jobs"] == 2
    stages = plan["projection"]["stages"]
    # 2 methods x 6 passes of samples ... as the pipeline makes them
    assert stages["samples"]["tasks"] == 6
    assert stages["vocabularies"]["tasks"] == 6 * 2        # 6 held-out passes x (ha, vlad)
    assert stages["encodings"]["tasks"] == 6
    # 6 query passes x (ha, vlad, and the fast path's two rows of ha: --fast-path all by default)
    assert stages["matching"]["tasks"] == 6 * 4
    walls = plan["projection"]["wall_s"]
    assert walls["1"] >= walls["2"] >= walls["8"] >= walls["64"] > 0
    assert plan["sgemm_gflops"] > 0
    assert all(v > 0 for v in plan["rates_cpu_s_per_unit"].values())
    printed = stdout + err
    for word in ("samples", "vocabularies", "encodings", "matching", "total", "sgemm", "64 workers"):
        assert word in printed
    total_line = next(line for line in printed.splitlines() if line.strip().startswith("total"))
    assert int(total_line.split()[1]) == sum(s["tasks"] for s in stages.values()) == 48
    assert not (out / "cache").exists() and not (out / "results.json").exists()


def test_plan_is_refused_with_sequences(tmp_path, capsys):
    code, _, err = run(capsys, "evaluate", "--sequences", tmp_path, tmp_path, "--out",
                       tmp_path / "o", "--plan")
    assert code == 1 and "--plan" in err


def test_planned_synthetic_passes_are_the_generated_ones(tmp_path):
    from edge.evaluate.dataset import list_passes
    from edge.synth import generate
    from edge.synth.site import planned_passes

    planned = planned_passes(corridors=1, passes=2, seed=3, scale="mini")
    made = list_passes(generate(tmp_path / "w", corridors=1, passes=2, seed=3, scale="mini",
                                jobs=1, show_progress=False)[0].parent.parent)
    assert [(q["route"], q["pass_id"], q["device_profile"], q["n_frames"]) for q in planned] == \
        [(p.route, p.pass_id, p.device, p.n_frames) for p in made]


def test_plan_of_a_synthetic_world_renders_one_pass_only(tmp_path, capsys):
    out = tmp_path / "plan"
    code, _, err = run(capsys, "evaluate", "--synthetic", "mini", "--routes", "C1", "--out", out,
                       "--methods", "dsift:ha", "--k-ha", "16", "--fast-path", "none", "--plan")
    assert code == 0, err
    plan = json.loads((out / "plan.json").read_text())
    assert plan["passes"] == 10 and plan["routes"] == ["C1"] and plan["frame_stride"] == 2
    assert not (out / "world").exists()
    assert len(list((out / "plan-probe").rglob("pass.sqlite"))) == 1


def test_a_later_plan_shows_what_the_tasks_of_earlier_runs_cost(world, tmp_path, capsys):
    out = tmp_path / "run"
    args = ["evaluate", "--world", world, "--out", out, "--methods", "dsift:ha", "--k-ha", "8",
            "--fast-path", "none", "--no-route-id", "--preset", "mini"]
    code, stdout, err = run(capsys, *args)
    assert code == 0, err
    assert "edge evaluate plan:" not in stdout
    assert (out / "results.json").is_file() and (out / "cache" / "costs.jsonl").is_file()
    code, stdout, err = run(capsys, *args, "--plan")
    assert code == 0, err
    assert "measured by earlier runs in this cache" in stdout
    assert "vocabularies" in stdout.split("measured by earlier runs")[1]


@pytest.mark.parametrize("extra, plan", [([], "first"), (["--preset", "mini"], "no"),
                                         (["--plan"], "only")])
def test_paper_preset_runs_plan_first(world, tmp_path, capsys, monkeypatch, extra, plan):
    import edge.evaluate.run as run_module

    seen = {}
    monkeypatch.setattr(run_module, "run_passes", lambda *a, **kw: seen.update(kw) or "report")
    code, _, err = run(capsys, "evaluate", "--world", world, "--out", tmp_path / "o", *extra)
    assert code == 0, err
    assert seen["plan"] == plan


def test_a_world_rendered_again_keys_the_same_cache(tmp_path):
    """Rendering a synthetic world again gives the same passes, fingerprint for fingerprint,
    so a rerun after the world was regenerated reuses its cache; another seed does not."""
    from edge.evaluate.dataset import list_passes
    from edge.synth import generate

    def fingerprints(folder, seed):
        generate(folder, corridors=1, passes=2, seed=seed, scale="mini", jobs=1,
                 show_progress=False)
        return [p.fingerprint for p in list_passes(folder)]

    first = fingerprints(tmp_path / "a", 4)
    assert fingerprints(tmp_path / "b", 4) == first
    assert not set(fingerprints(tmp_path / "c", 5)) & set(first)
