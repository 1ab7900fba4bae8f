"""`make smoke-test` as tests, so it runs beside the other tests on the pytest workers (and shares
the session's compilation cache) instead of after them: train ssd_mamba2 on rugged at the smoke
preset's tiny sizes, write an orbax checkpoint, reload it and evaluate it from the command line,
writing the evaluation's JSON (and video, where MuJoCo can render offscreen)."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from types import SimpleNamespace

import pytest


def _cli(module: str, *args: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, capture_output=True, text=True, timeout=900)


def _egl_renders() -> bool:
    probe = ("import mujoco; m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size=\"1\"/></worldbody>"
             "</mujoco>'); mujoco.Renderer(m, 8, 8)")  # fmt: skip
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, timeout=60).returncode == 0


def _evaluate_args(run) -> list[str]:
    return ["mjx_quad.evaluate", "--checkpoint", str(run), "--env", "rugged", "--episodes", "4"]


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    root = tmp_path_factory.mktemp("smoke")
    train = _cli("mjx_quad.train", "--env", "rugged", "--model", "ssd_mamba2", "--preset", "smoke", "--run-dir", "run",
                 cwd=root)  # fmt: skip
    assert train.returncode == 0, train.stderr[-3000:]
    out = root / "eval"
    out.mkdir()
    video = _egl_renders()
    evaluate = _cli(*_evaluate_args(root / "run"), "--json", "m.json", *(("--video", "clip.gif") if video else ()), cwd=out)
    assert evaluate.returncode == 0, evaluate.stderr[-3000:]
    summary = json.loads((root / "run" / "summary.json").read_text())
    return SimpleNamespace(run=root / "run", out=out, train=train, summary=summary, evaluate=evaluate, video=video)


def test_smoke_run_trains_its_budget_and_checkpoints_it(smoke):
    assert "compiled in" in smoke.train.stdout and "ETA" in smoke.train.stdout
    assert smoke.summary["env_steps"] == smoke.summary["config"]["ppo"]["total_env_steps"] > 0
    steps = [int(p.name) for p in (smoke.run / "checkpoints").iterdir() if p.name.isdigit()]
    assert max(steps) == smoke.summary["env_steps"]


def test_commands_print_no_upstream_warp_notice(smoke):
    # mujoco-mjx prints "Failed to import warp" when its optional Warp backend is absent; we use
    # MJX's JAX backend, so our commands hide that line (mjx_quad/_mjx.py).
    for run in (smoke.train, smoke.evaluate):
        assert "Failed to import" not in run.stdout + run.stderr


def test_evaluation_reloads_the_checkpoint_and_writes_its_metrics(smoke):
    assert "Distance Moved (m)" in smoke.evaluate.stdout and "Return" in smoke.evaluate.stdout
    metrics = json.loads((smoke.out / "m.json").read_text())
    assert metrics["episodes"] == 4 and metrics["env"] == "rugged" and metrics["step"] == smoke.summary["env_steps"]
    # One seed: the table's spread is over its 4 episodes (a spread over one seed is always 0).
    assert metrics["spread"] == "episodes" and metrics["summary"] == metrics["per_seed"][0]
    assert metrics["summary"]["return"]["n"] == 4 and "(mean +/- std over episodes;" in smoke.evaluate.stdout


def test_evaluation_video_shows_the_robot_beside_its_depth(smoke):
    if not smoke.video:
        pytest.skip("no EGL: MuJoCo cannot render offscreen on this machine")
    from PIL import Image

    gif = Image.open(smoke.out / "clip.gif")
    assert gif.n_frames >= 2 and gif.size == (640, 320)  # third-person view beside the depth stack
    assert sorted(p.name for p in smoke.out.iterdir()) == ["clip.gif", "m.json"]  # no partial file left


def test_unknown_video_format_fails_at_once_and_writes_nothing(smoke, tmp_path):
    bad = _cli(*_evaluate_args(smoke.run), "--video", "clip.avi", "--json", "m.json", cwd=tmp_path)
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines()[-1] == "error: --video 'clip.avi': unknown format; valid: .gif, .mp4"
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize(
    "args, message",
    [
        (["--json", "nodir/m.json"], "error: --json 'nodir/m.json': directory 'nodir' does not exist"),
        (["--max-steps", "0"], "error: --max-steps=0 must be > 0"),
        (["--episodes", "-2"], "error: --episodes=-2 must be > 0"),
        (["--env", "mars"], "error: unknown env 'mars'; valid: thin, rugged, sphere, flat, moving"),
        (["env.scene.foo=1"], "error: unknown config field 'env.scene.foo'; SceneConfig has: terrain, obstacle,"),
        (["env.depth.height=8"], "error: override 'env.depth.height=8': evaluation may change only the scene"),
        (["--env", "flat", "env.scene.obstacle=cube"], "error: unknown env.scene.obstacle 'cube'; valid: none, pillar"),
        (["--randomize-only", "latency,lag"], "error: unknown randomisation factor 'lag'; valid: kp, kd,"),
    ],
)
def test_bad_evaluation_input_fails_before_evaluating_and_writes_nothing(smoke, args, message, tmp_path, monkeypatch,
                                                                         capsys):  # fmt: skip
    from mjx_quad import evaluate

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))  # main appends its defaults
    assert evaluate.main(["--checkpoint", str(smoke.run), *args]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert lines == [lines[0]] and lines[0].startswith(message), lines
    assert not any(tmp_path.iterdir())


def _evaluation_env(smoke, monkeypatch, *args, **kwargs):
    """(trained env config, the env config `evaluate(smoke.run, *args, **kwargs)` would evaluate on),
    caught before anything compiles."""
    from mjx_quad import evaluate
    from mjx_quad.checkpoint import read_config

    seen = {}

    def capture(train_cfg, env_cfg, *rest):
        seen["env"] = env_cfg
        raise RuntimeError("captured")

    monkeypatch.setattr(evaluate, "_eval_program", capture)
    with pytest.raises(RuntimeError, match="captured"):
        evaluate.evaluate(str(smoke.run), *args, **kwargs)
    return read_config(smoke.run).env, seen["env"]


def test_scene_overrides_change_only_the_evaluation_scene(smoke, monkeypatch):
    # Walls on the empty plane: the probe of session 32 (what does a thin-trained policy walk towards?).
    from mjx_quad.config import SCENES

    trained, env = _evaluation_env(smoke, monkeypatch, "flat", episodes=2, scene_overrides=("env.scene.wall_y=3.1",))
    assert env.scene_name == "flat" and env.scene.wall_y == 3.1
    assert dataclasses.replace(env.scene, wall_y=0.0) == SCENES["flat"]  # nothing else of the scene moved
    assert (env.robot, env.depth, env.reward) == (trained.robot, trained.depth, trained.reward)


def test_randomize_only_draws_the_named_factors_and_pins_the_rest(smoke, monkeypatch):
    trained, env = _evaluation_env(smoke, monkeypatch, episodes=2, randomize_only=("friction", "latency"))
    dr = env.randomization
    assert dr.enabled and (dr.friction, dr.latency) == (trained.randomization.friction, trained.randomization.latency)
    assert dr.kp == (trained.robot.kp,) * 2 and dr.mass_scale == (1.0, 1.0) and dr.motor_friction == (0.0, 0.0)


def test_an_export_archive_as_checkpoint_says_to_unpack_it(smoke, tmp_path, monkeypatch, capsys):
    from mjx_quad import checkpoint, evaluate

    archive = checkpoint.export_policy(smoke.run, tmp_path / "policy.tar.gz")
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))
    assert evaluate.main(["--checkpoint", str(archive)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: checkpoint path ") and "is a file" in err and "tar -xzf policy.tar.gz" in err, err
