"""The training CLI and checkpoints: bad input fails at once, runs resume exactly, policies load."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import jax
import numpy as np
import pytest
from conftest import smoke_config

from mjx_quad import checkpoint, train

# Tiny, quick-to-compile run: flat ground, the blind MLP policy, 4 iterations of 8 envs x 8 steps,
# two per jitted call (so the run passes through a checkpoint mid-way, and the run that asks for
# three per call falls back to this same compiled program).
TINY = ("--env", "flat", "--model", "proprio_only", "--preset", "smoke", "train.checkpoint_every=2",
        "model.fused_actor_critic=True", "train.iterations_per_call=2")  # fmt: skip


def _cli(args, tmp_path):
    return subprocess.run([sys.executable, "-m", "mjx_quad.train", *args], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120)  # fmt: skip


@pytest.mark.parametrize(
    "args, message",
    [
        (["--env", "foo"], "error: unknown env 'foo'; valid: thin, rugged, sphere, flat, moving"),
        (["--model", "lstm"], "error: unknown model 'lstm'; valid: ssd_mamba2, transformer, transformer_vision, "
                              "mamba2_vision, proprio_only"),  # fmt: skip
        (["--num-envs", "0"], "error: --num-envs=0 must be > 0"),
        (["--num-envs", "6"], "error: ppo.minibatch_size=1024 must divide num_envs*unroll_length=48"),
        (["ppo.learning_rat=1"], "error: unknown config field 'ppo.learning_rat'"),
        (["env.depth.height=abc"], "error: config field 'env.depth.height': cannot use 'abc'"),
        (["--preset", "huge"], "error: unknown preset 'huge'; valid: paper, smoke"),
        (["--resume"], "error: --resume: run directory"),
        (["--time-limit", "-1"], "error: --time-limit=-1.0 must be > 0 seconds"),
        (["--time-limit", "nan"], "error: --time-limit=nan must be > 0 seconds"),
        (["--num-seeds", "2", "model.fused_actor_critic=True"],
         "error: model.fused_actor_critic=True with train.num_seeds=2: the vmapped seeds"),
        (["--coordinator", "host0"], "error: --coordinator='host0' must be HOST:PORT (port 1-65535) or 'auto'"),
        (["--coordinator", "host0:1234", "--num-processes", "2", "--process-id", "2"],
         "error: --process-id=2 must be in 0..1 (--num-processes=2)"),
        (["--coordinator", "host0:1234", "--num-processes", "2"],
         "error: --coordinator=host0:1234 needs --num-processes N and --process-id I"),
        (["--process-id", "1"], "error: --num-processes and --process-id need --coordinator HOST:PORT"),
    ],
)
def test_bad_input_fails_with_one_clear_line_and_writes_nothing(args, message, tmp_path, monkeypatch, capsys):
    # In this process (each case fails before any device work; a subprocess would cost ~6 s of
    # imports): `python -m mjx_quad.train` exits with what main returns.
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))  # main appends its defaults
    assert train.main(["--run-dir", "out", *args]) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(message), err
    assert not (tmp_path / "out").exists()


def test_run_dir_of_another_run_is_refused(tmp_path):
    run = tmp_path / "out"
    checkpoint.write_config(run, smoke_config("thin"))
    result = _cli(["--run-dir", "out", "--resume", *TINY], tmp_path)
    assert result.returncode == 2 and "holds another run's config" in result.stderr
    result = _cli(["--run-dir", "out", *TINY], tmp_path)
    assert result.returncode == 2 and "is not empty" in result.stderr


@pytest.mark.parametrize("resume", [True, False])
def test_a_directory_that_holds_no_run_is_left_untouched(resume, tmp_path, monkeypatch, capsys):
    # --resume on a folder of the user's (no config.json) must not start a fresh run inside it.
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "todo.txt").write_text("mine")
    (tmp_path / "file").write_text("mine")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))
    assert train.main(["--run-dir", "notes", *(["--resume"] if resume else [])]) == 2
    assert train.main(["--run-dir", "file", "--resume"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    first = "error: --resume: notes holds no mjx_quad run (no config.json)" if resume else \
        "error: run directory notes is not empty"  # fmt: skip
    assert err[0].startswith(first) and err[1] == "error: --run-dir file is a file, not a directory", err
    assert sorted(p.name for p in (tmp_path / "notes").iterdir()) == ["todo.txt"]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("runs") / "a"
    assert train.main(["--run-dir", str(run), *TINY]) == 0
    return run


def _params(run):
    return jax.tree.leaves(checkpoint.load_policy(run).params)


def _log_rows(run) -> list[dict]:
    """The rows of `run`'s metrics.jsonl, one per logged iteration."""
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def test_resume_after_a_crash_continues_exactly(finished_run, tmp_path, capsys):
    mngr = checkpoint.manager(finished_run)
    steps = mngr.all_steps()
    assert len(steps) >= 2
    # Simulate a crash just before the last checkpoint completed: drop it, leave a half-written one.
    crashed = tmp_path / "b"
    shutil.copytree(finished_run, crashed)
    shutil.rmtree(crashed / "checkpoints" / str(steps[-1]))
    (crashed / "checkpoints" / f"{steps[-1]}.orbax-checkpoint-tmp-1234").mkdir()
    assert checkpoint.manager(crashed).latest_step() == steps[-2]
    assert train.main(["--run-dir", str(crashed), "--resume"]) == 0
    assert checkpoint.manager(crashed).latest_step() == steps[-1]
    # The overall rate covers this call's steps only, not those trained before the resume.
    # (train_s from summary.json: the printed one is rounded to 0.1 s, coarse for a tiny run.)
    rate = float(re.search(r"([\d,]+) env steps/s overall", capsys.readouterr().out)[1].replace(",", ""))
    summary = json.loads((crashed / "summary.json").read_text())
    rate_times_seconds = rate * summary["train_s"]
    assert 0.5 * (steps[-1] - steps[-2]) <= rate_times_seconds <= 1.5 * (steps[-1] - steps[-2]) < steps[-1]
    # summary.json's total covers both calls: the first run's time up to the resumed checkpoint,
    # read off the first run's own log rows (each row: its samples at its call's rate), plus this
    # call's rows, which add up to this call's training time; the iterations the crash lost count once.
    # Exact sums, not a ratio of two timings, so a loaded machine cannot fail it.
    first = json.loads((finished_run / "summary.json").read_text())
    assert first["train_s_total"] == pytest.approx(first["train_s"], rel=1e-6)

    def seconds(rows, env_steps_before):
        samples = np.diff([env_steps_before] + [row["env_steps"] for row in rows])
        return sum(n / row["env_steps_per_s"] for n, row in zip(samples, rows))

    before_crash = [row for row in _log_rows(finished_run) if row["env_steps"] <= steps[-2]]
    resumed_rows = _log_rows(crashed)
    assert resumed_rows[: len(before_crash)] == before_crash  # the rows before the crash are kept as they were
    trained_before_s = seconds(before_crash, 0)
    this_call_s = seconds(resumed_rows[len(before_crash) :], steps[-2])
    assert 0 < trained_before_s < first["train_s_total"]
    assert this_call_s == pytest.approx(summary["train_s"], rel=1e-6)
    assert summary["train_s_total"] == pytest.approx(trained_before_s + this_call_s, rel=1e-9)
    assert summary["env_steps_per_s"] == pytest.approx(summary["env_steps"] / summary["train_s_total"], rel=1e-9)
    iterations = [row["iteration"] for row in resumed_rows]
    assert iterations == list(range(1, len(iterations) + 1))  # re-run iterations are logged once
    for a, b in zip(_params(finished_run), _params(crashed)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_load_policy_acts_and_rejects_bad_paths(finished_run, tmp_path):
    policy = checkpoint.load_policy(finished_run)
    obs = {"proprio": np.zeros((3, 93), np.float32), "depth": np.zeros((3, *policy.config.env.depth.shape), np.float32)}
    action = np.asarray(policy.act(obs))
    assert action.shape == (3, 12) and np.all(np.abs(action) <= 1)
    with pytest.raises(checkpoint.CheckpointError, match="does not exist"):
        checkpoint.load_policy(tmp_path / "missing")
    (tmp_path / "foreign" / "7").mkdir(parents=True)
    (tmp_path / "foreign" / "7" / "weights.bin").write_bytes(b"\0" * 16)
    with pytest.raises(checkpoint.CheckpointError):
        checkpoint.load_policy(tmp_path / "foreign")
    # A checkpoint directory whose files were damaged.
    damaged = tmp_path / "damaged"
    shutil.copytree(finished_run, damaged)
    last = checkpoint.manager(damaged).latest_step()
    for f in (damaged / "checkpoints" / str(last) / "meta").rglob("*"):
        if f.is_file():
            f.write_text("not json")
    with pytest.raises(checkpoint.CheckpointError, match="unreadable|not an mjx_quad"):
        checkpoint.load_policy(damaged)


def test_an_exported_run_resumes_its_learner_with_fresh_environments(finished_run, tmp_path):
    # The export drops the environments (~0.5 GB at paper sizes) but keeps the learner, so a run
    # can move between machines: same parameters, optimiser, normaliser, RNG and counters.
    steps = checkpoint.manager(finished_run).all_steps()
    stopped = tmp_path / "stopped"
    shutil.copytree(finished_run, stopped)
    shutil.rmtree(stopped / "checkpoints" / str(steps[-1]))
    archive = checkpoint.export_policy(stopped, tmp_path / "run.tar.gz")
    moved = tmp_path / "moved"
    with tarfile.open(archive) as tar:
        tar.extractall(moved, filter="data")
    assert not (moved / "checkpoints" / str(steps[-2]) / "state").exists()
    config = checkpoint.read_config(finished_run)
    init, _ = train._programs(config)
    live = init(jax.vmap(jax.random.PRNGKey)(np.arange(config.train.num_seeds) + 7))
    whole_state, step, whole = checkpoint.restore_state(stopped, live, config)
    learner_state, step_b, learner_whole = checkpoint.restore_state(moved, live, config)
    assert whole and not learner_whole and step == step_b == steps[-2]
    for name in ("params", "opt_state", "normalizer", "rng", "env_steps", "iteration"):
        for a, b in zip(jax.tree.leaves(getattr(whole_state, name)), jax.tree.leaves(getattr(learner_state, name))):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for a, b in zip(jax.tree.leaves(learner_state.env_state), jax.tree.leaves(live.env_state)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))  # the fresh environments
    assert train.main(["--run-dir", str(moved), "--resume"]) == 0
    assert checkpoint.manager(moved).latest_step() == steps[-1]
    iterations = [row["iteration"] for row in _log_rows(moved)]
    assert iterations == list(range(1, len(iterations) + 1))  # the log continues where the export stopped
    # A policy-only archive (no learner item, as exports made before this existed) is refused.
    shutil.rmtree(moved / "checkpoints" / str(steps[-1]))
    shutil.rmtree(moved / "checkpoints" / str(steps[-2]) / "learner")
    with pytest.raises(checkpoint.CheckpointError, match="holds a policy only"):
        checkpoint.restore_state(moved, live, config)


def test_policy_trained_on_a_gpu_loads_and_acts_on_the_cpu(tmp_path):
    # A real actor-only export written on an H100 (the 8-frame seed 2 of experiments/results/
    # thin_training_24m): orbax records the device topology it was saved from, and load_policy
    # must restore onto this process's CPU.
    archive = Path(__file__).parents[1] / "experiments/results/thin_training_24m/ssd_mamba2_frames8_seed2_policy.tar.gz"
    with tarfile.open(archive) as tar:
        tar.extractall(tmp_path, filter="data")
    policy = checkpoint.load_policy(tmp_path)
    assert policy.step == 24_576_000 and policy.config.model.backbone == "ssd_mamba2"
    assert policy.config.env.depth.frames == 8
    assert all(x.devices() == {jax.devices("cpu")[0]} for x in jax.tree.leaves(policy.params))
    rng = np.random.default_rng(0)
    depth_shape = policy.config.env.depth.shape  # the stack the policy was trained on (4, 8 or 16 frames)
    obs = {"proprio": rng.normal(size=(4, 93)).astype(np.float32), "depth": rng.uniform(0, 1, (4, *depth_shape)).astype(np.float32)}
    action = np.asarray(policy.act(obs))
    assert action.shape == (4, 12) and np.all(np.isfinite(action)) and np.all(np.abs(action) <= 1)
    assert np.std(action, axis=0).max() > 1e-3  # a trained policy reacts to its observations


def test_metrics_and_config_are_written(finished_run):
    lines = (finished_run / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 4
    assert checkpoint.read_config(finished_run).model.backbone == "proprio_only"
    assert any(Path(finished_run / "tb").iterdir())


def test_a_last_call_past_the_budget_keeps_only_the_budget(finished_run, tmp_path):
    # 3 iterations per call do not divide a 4-iteration budget (a second call of 3 would end at 6):
    # the run uses 2 per call and ends exactly where the fixture's run ended, in the same state.
    run = tmp_path / "c"
    assert train.main(["--run-dir", str(run), *TINY, "train.iterations_per_call=3"]) == 0
    assert checkpoint.manager(run).latest_step() == checkpoint.manager(finished_run).latest_step() == 256
    rows = _log_rows(run)
    assert [r["iteration"] for r in rows] == [1, 2, 3, 4] and rows[-1]["env_steps"] == 256
    assert checkpoint.read_config(run).train.iterations_per_call == 2  # the fitted count, which --resume reuses
    ours, reference = checkpoint.load_policy(run), checkpoint.load_policy(finished_run)
    for a, b in zip(jax.tree.leaves((ours.params, ours.normalizer)), jax.tree.leaves((reference.params, reference.normalizer))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_first_episodes_are_staggered_over_the_time_limit():
    from mjx_quad.config import apply_overrides
    from mjx_quad.envs import make_env
    from mjx_quad.models.policies import make_policy
    from mjx_quad.ppo.train_step import init_train_state

    cfg = apply_overrides(smoke_config("flat"), ["model.backbone=proprio_only", "ppo.num_envs=64", "ppo.minibatch_size=64"])
    env = make_env("flat", cfg.env)
    ac = make_policy(cfg.model, 93, env.observation_shapes["depth"], env.action_size)
    limit = cfg.env.termination.episode_length
    lengths = {}
    for stagger in (True, False):
        run_cfg = apply_overrides(cfg, [f"ppo.stagger_episodes={stagger}"])
        state = jax.jit(lambda k, c=run_cfg: init_train_state(env, ac, c, k))(jax.random.PRNGKey(0))
        lengths[stagger] = np.asarray(state.env_state.info.episode.length)
    assert lengths[True].min() >= 0 and lengths[True].max() < limit
    assert len(np.unique(lengths[True])) > limit // 2  # 64 draws over 16 values cover most of them
    assert np.all(lengths[False] == 0)


def test_exported_policy_loads_and_acts_like_the_run(finished_run, tmp_path):
    import tarfile

    archive = checkpoint.export_policy(finished_run, tmp_path / "policy.tar.gz")
    with tarfile.open(archive) as tar:
        names = tar.getnames()
        tar.extractall(tmp_path / "copy", **({"filter": "data"} if hasattr(tarfile, "data_filter") else {}))
    assert "config.json" in names and not any("/state" in n for n in names)
    original, copy = checkpoint.load_policy(finished_run), checkpoint.load_policy(tmp_path / "copy")
    assert copy.step == original.step
    rng = np.random.default_rng(0)
    obs = {"proprio": rng.normal(size=(4, 93)).astype(np.float32),
           "depth": rng.normal(size=(4, *original.config.env.depth.shape)).astype(np.float32)}  # fmt: skip
    np.testing.assert_array_equal(np.asarray(original.act(obs)), np.asarray(copy.act(obs)))
    with pytest.raises(checkpoint.CheckpointError, match=r"must end in \.tar\.gz"):
        checkpoint.export_policy(finished_run, tmp_path / "policy.zip")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy", "policy.tar.gz"]  # no partial archive


def test_a_policy_only_export_leaves_out_the_learner_and_loads(finished_run, tmp_path):
    import tarfile

    archive = checkpoint.export_policy(finished_run, tmp_path / "policy.tar.gz", learner=False)
    with tarfile.open(archive) as tar:
        assert not any("/learner" in n for n in tar.getnames())
        tar.extractall(tmp_path / "copy", **({"filter": "data"} if hasattr(tarfile, "data_filter") else {}))
    original, copy = checkpoint.load_policy(finished_run), checkpoint.load_policy(tmp_path / "copy")
    assert copy.step == original.step
    for a, b in zip(jax.tree.leaves((original.params, original.normalizer)), jax.tree.leaves((copy.params, copy.normalizer))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # Resuming it is refused ("holds a policy only"): test_an_exported_run_resumes_... covers that.


def test_an_actor_only_export_drops_the_value_network_and_acts_the_same(finished_run, tmp_path):
    import tarfile

    assert checkpoint.main(["export", "--actor-only", str(finished_run), str(tmp_path / "actor.tar.gz")]) == 0
    policy_only = checkpoint.export_policy(finished_run, tmp_path / "policy.tar.gz", learner=False)
    with tarfile.open(tmp_path / "actor.tar.gz") as tar:
        assert not any("/learner" in n or "/state" in n for n in tar.getnames())
        tar.extractall(tmp_path / "copy", **({"filter": "data"} if hasattr(tarfile, "data_filter") else {}))
    assert (tmp_path / "actor.tar.gz").stat().st_size < policy_only.stat().st_size
    original, copy = checkpoint.load_policy(finished_run), checkpoint.load_policy(tmp_path / "copy")
    assert copy.step == original.step and set(copy.params) == {"policy"} and "value" in original.params
    for a, b in zip(jax.tree.leaves((original.params["policy"], original.normalizer)),
                    jax.tree.leaves((copy.params["policy"], copy.normalizer))):  # fmt: skip
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    d = original.config.env.depth
    obs = {"proprio": np.random.default_rng(1).normal(size=(4, 93)).astype(np.float32),
           "depth": np.zeros((4, d.frames, d.height, d.width), np.float32)}  # fmt: skip
    np.testing.assert_array_equal(np.asarray(original.act(obs)), np.asarray(copy.act(obs)))
    with pytest.raises(checkpoint.CheckpointError, match="holds a policy only"):  # evaluable, not resumable
        checkpoint.restore_state(tmp_path / "copy", None, original.config)
    with pytest.raises(checkpoint.CheckpointError, match="cannot keep the learner"):
        checkpoint.export_policy(finished_run, tmp_path / "bad.tar.gz", critic=False)
    # Nothing half-written beside the archives: the temporary actor checkpoint is gone.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["actor.tar.gz", "copy", "policy.tar.gz"]
    # The export itself (already without its critic) exports again.
    assert checkpoint.main(["export", "--actor-only", str(tmp_path / "copy"), str(tmp_path / "again.tar.gz")]) == 0
