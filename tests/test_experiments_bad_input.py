"""The paper experiments refuse bad input at once: exit code 2, one `error: ...` line on stderr that
names the value, and nothing written (no empty --out either). Every case runs the script in-process
and fails before any device work; training, evaluation and measuring are replaced by a function
that fails the test, so a check that came too late shows here as that failure, not as a long run."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

import baselines  # noqa: E402
import complexity_table  # noqa: E402
import frame_ablation  # noqa: E402
import sample_efficiency  # noqa: E402
import selectivity  # noqa: E402
import zero_shot  # noqa: E402
from conftest import smoke_config  # noqa: E402

from mjx_quad import complexity, train  # noqa: E402
from mjx_quad.checkpoint import write_config  # noqa: E402


@pytest.fixture(autouse=True)
def no_device_work(monkeypatch, tmp_path):
    def refuse(*args, **kwargs):
        raise AssertionError("bad input reached training, evaluation or measuring")

    for module in (baselines, frame_ablation, zero_shot, sample_efficiency):
        for name in ("train_run", "evaluate_run", "learning_curves", "plot_curves"):
            if hasattr(module, name):
                monkeypatch.setattr(module, name, refuse)
    monkeypatch.setattr(train, "train", refuse)
    monkeypatch.setattr(complexity, "run", refuse)
    monkeypatch.chdir(tmp_path)  # a stray relative write would land here, and show in `unchanged`


def files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def refused(capsys, tmp_path, main, *argv: str) -> str:
    """Runs main(argv) expecting exit code 2, one error line (last, after argparse's usage if any)
    and no file written under tmp_path; returns the error line."""
    before = files(tmp_path)
    with pytest.raises(SystemExit) as e:
        main(list(argv))
    err = capsys.readouterr().err
    assert e.value.code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert lines and [l for l in lines if re.match(r"(\S+: )?error: ", l)] == [lines[-1]], err
    assert files(tmp_path) == before
    return lines[-1]


def run_dir(path: Path, scene: str = "thin", backbone: str = "ssd_mamba2", finished: bool = True) -> Path:
    """A run directory with only its config (and summary): enough for every check, nothing to load."""
    write_config(path, smoke_config(scene, f"model.backbone={backbone}"))
    if finished:
        (path / "summary.json").write_text("{}")
    return path


@pytest.mark.parametrize(
    "argv, named",
    [
        (["--seeds", "0"], "--seeds: expected an integer > 0, got '0'"),
        (["--backbones", "foo"], "'foo'"),
        (["--total-steps", "-5"], "--total-steps: expected an integer > 0, got '-5'"),
        (["--total-steps", "0"], "--total-steps: expected an integer > 0, got '0'"),  # was: the 24.6 M default, silently
        (["--quick", "--backbones", "ssd_mamba2,foo"], "'foo'"),  # was: ssd_mamba2 trained first
        (["--backbones", "ssd_mamba2,ssd_mamba2"], "twice"),
        (["--episodes", "0"], "--episodes: expected an integer > 0, got '0'"),  # was: refused only at evaluation, after training
        (["--seeds", "two"], "--seeds: expected an integer > 0, got 'two'"),
    ],
)
def test_baselines_refuses_bad_arguments_before_training(capsys, tmp_path, argv, named):
    line = refused(capsys, tmp_path, baselines.main, *argv, "--out", str(tmp_path / "out"))
    assert named in line
    if "foo" in named:
        assert "ssd_mamba2" in line and "proprio_only" in line  # what is allowed


def test_baselines_refuses_an_out_that_is_a_file(capsys, tmp_path):
    (tmp_path / "out").write_text("not a folder")
    assert "is a file" in refused(capsys, tmp_path, baselines.main, "--quick", "--out", str(tmp_path / "out"))


@pytest.mark.parametrize("layout", ["missing", "empty", "one_run"])
def test_zero_shot_names_the_run_folders_it_expects(capsys, tmp_path, layout):
    runs = tmp_path / "runs"
    if layout == "empty":
        runs.mkdir()
    elif layout == "one_run":  # --runs names a run, not baselines.py's folder of runs
        run_dir(runs)
    line = refused(capsys, tmp_path, zero_shot.main, "--runs", str(runs), "--out", str(tmp_path / "out"))
    assert f"--runs {runs}" in line and f"{runs}/<backbone> with config.json" in line and "ssd_mamba2" in line


@pytest.mark.parametrize(
    "folder, scene, backbone, finished, named",
    [
        ("foo", "thin", "ssd_mamba2", True, "foo is not named after a backbone"),  # was: a TypeError after 78 s
        ("ssd_mamba2", "rugged", "ssd_mamba2", True, "trained on 'rugged'; need 'ssd_mamba2' trained on 'thin'"),
        ("transformer", "thin", "ssd_mamba2", True, "is a 'ssd_mamba2' run trained on 'thin'; need 'transformer'"),
        ("ssd_mamba2", "thin", "ssd_mamba2", False, "no finished run at"),
    ],
)
def test_zero_shot_checks_each_runs_config_first(capsys, tmp_path, folder, scene, backbone, finished, named):
    runs = tmp_path / "runs"
    run_dir(runs / "proprio_only", "thin", "proprio_only")  # a good one beside it
    run_dir(runs / folder, scene, backbone, finished)
    line = refused(capsys, tmp_path, zero_shot.main, "--runs", str(runs), "--out", str(tmp_path / "out"))
    assert named in line and str(runs / folder) in line


def test_zero_shot_refuses_zero_episodes(capsys, tmp_path):
    run_dir(tmp_path / "runs" / "ssd_mamba2")
    argv = ("--runs", str(tmp_path / "runs"), "--episodes", "0", "--out", str(tmp_path / "out"))
    assert "--episodes: expected an integer > 0, got '0'" in refused(capsys, tmp_path, zero_shot.main, *argv)


@pytest.mark.parametrize("scenes, named", [("thin", "'thin'"), ("flat,foo", "'foo'"), (",", "','")])
def test_zero_shot_refuses_a_scene_it_cannot_transfer_to(capsys, tmp_path, scenes, named):
    run_dir(tmp_path / "runs" / "ssd_mamba2")
    argv = ("--runs", str(tmp_path / "runs"), "--scenes", scenes, "--out", str(tmp_path / "out"))
    line = refused(capsys, tmp_path, zero_shot.main, *argv)
    assert "--scenes" in line and named in line and "rugged, sphere, flat, moving" in line, line


@pytest.mark.parametrize(
    "argv, named",
    [
        (["--seeds", "0"], "--seeds: expected an integer > 0, got '0'"),
        (["--episodes", "0"], "--episodes: expected an integer > 0, got '0'"),  # was: training started
        (["--episodes", "0", "--runs", "RUNS"], "--episodes: expected an integer > 0, got '0'"),  # was: a ValueError at evaluation
        (["--total-steps", "0"], "--total-steps: expected an integer > 0, got '0'"),
        (["--seeds", "1", "--runs", "MISSING"], "no finished run at"),
    ],
)
def test_frame_ablation_refuses_bad_arguments_before_training(capsys, tmp_path, argv, named):
    run_dir(tmp_path / "runs" / "ssd_mamba2")  # 4 frames, 1 seed, on thin
    argv = [{"RUNS": str(tmp_path / "runs"), "MISSING": str(tmp_path / "nothing")}.get(a, a) for a in argv]
    assert named in refused(capsys, tmp_path, frame_ablation.main, *argv, "--out", str(tmp_path / "out"))


def test_frame_ablation_refuses_a_foreign_four_frame_run_with_code_2(capsys, tmp_path):
    run_dir(tmp_path / "runs" / "ssd_mamba2", "rugged")
    argv = ("--seeds", "1", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "out"))
    line = refused(capsys, tmp_path, frame_ablation.main, *argv)
    assert "('ssd_mamba2', 'rugged', 4, 1); need ('ssd_mamba2', 'thin', 4, 1)" in line


def complexity_result() -> dict:
    """The shape of `python -m mjx_quad.complexity --json`'s result, one row per table."""
    model = dict(backbone="ssd_mamba2", actor_params=554_536, size_mb=2.1, mflops=16.2, train_step_mb=400.0,
                 reference_sizes=dict(actor_params=342_940, mflops=11.0),
                 paper=dict(params=342_940, mflops=11.01, allocated_mb=411.39))  # fmt: skip
    scaling = dict(layer="mamba2_chunked", tokens=64, batch=8, forward_ms=1.0, train_ms=None, train_mb=3.0)
    return {"models": [model], "scaling": [scaling]}


def test_complexity_table_tabulates_a_well_formed_result(tmp_path):
    (tmp_path / "c.json").write_text(json.dumps(complexity_result()))
    out = complexity_table.main(["--from-json", str(tmp_path / "c.json"), "--out", str(tmp_path / "out")])
    assert "554,536" in (out / "models.md").read_text() and "mamba2_chunked" in (out / "scaling.md").read_text()


@pytest.mark.parametrize(
    "table, key, value, named",
    [
        ("scaling", "tokens", None, "'scaling' row 0 has no 'tokens'"),  # was: models.csv written, then a KeyError
        ("models", "paper", None, "'models' row 0 has no 'paper'"),
        ("models", "paper", {"params": 1}, "'models' row 0 has no 'paper.mflops'"),
        ("models", "actor_params", "many", "not a complexity result"),  # a value of the wrong type
        ("models", None, {}, "'models' is not a list of rows"),
    ],
)
def test_complexity_table_checks_a_saved_results_rows_before_writing(capsys, tmp_path, table, key, value, named):
    result = complexity_result()
    if key is None:
        result[table] = value
    elif value is None:
        del result[table][0][key]
    else:
        result[table][0][key] = value
    saved = tmp_path / "c.json"
    saved.write_text(json.dumps(result))
    line = refused(capsys, tmp_path, complexity_table.main, "--from-json", str(saved), "--out", str(tmp_path / "out"))
    assert f"--from-json {saved}" in line and named in line


def test_complexity_table_refuses_an_out_that_is_a_file(capsys, tmp_path):
    (tmp_path / "c.json").write_text(json.dumps(complexity_result()))
    (tmp_path / "out").write_text("kept")
    argv = ("--from-json", str(tmp_path / "c.json"), "--out", str(tmp_path / "out"))
    assert f"--out {tmp_path / 'out'} is a file" in refused(capsys, tmp_path, complexity_table.main, *argv)
    assert (tmp_path / "out").read_text() == "kept"


@pytest.mark.parametrize(
    "checkpoint, extra, named",
    [
        ("missing", [], "does not exist"),
        ("empty", [], "no mjx_quad checkpoint"),  # not a run
        ("config_only", [], "no mjx_quad checkpoint"),  # a run's config, no checkpoint
        ("transformer", [], "is a 'transformer' policy; need ssd_mamba2 or mamba2_vision"),
        ("missing", ["--envs", "0"], "--envs: expected an integer > 0, got '0'"),  # was: a ZeroDivisionError after 12 s
        ("missing", ["--steps", "-5"], "--steps: expected an integer > 0, got '-5'"),  # was: accepted, outputs written
    ],
)
def test_selectivity_refuses_a_bad_checkpoint_or_size_leaving_no_out(capsys, tmp_path, checkpoint, extra, named):
    ckpt = tmp_path / checkpoint
    if checkpoint == "empty":
        ckpt.mkdir()
    elif checkpoint == "config_only":
        run_dir(ckpt)
    elif checkpoint == "transformer":
        run_dir(ckpt, "thin", "transformer")
    argv = ("--checkpoint", str(ckpt), *extra, "--out", str(tmp_path / "out"))
    line = refused(capsys, tmp_path, selectivity.main, *argv)
    assert named in line and (extra or str(ckpt) in line)


@pytest.mark.parametrize(
    "argv, named",
    [
        (["--runs", "MISSING"], "no runs in it"),  # was: an empty --out left behind
        (["--runs", "EMPTY"], "no runs in it"),
        (["--smooth", "0"], "--smooth: expected an integer > 0, got '0'"),
        (["--smooth", "-3"], "--smooth: expected an integer > 0, got '-3'"),
        (["--fraction", "-2"], "--fraction: '-2'"),
        (["--fraction", "0"], "--fraction: '0'"),
        (["--fraction", "1.5"], "--fraction: '1.5'"),
        (["--fraction", "nan"], "--fraction: 'nan'"),
    ],
)
def test_sample_efficiency_refuses_bad_arguments_leaving_no_out(capsys, tmp_path, argv, named):
    (tmp_path / "runs" / "ssd_mamba2").mkdir(parents=True)
    (tmp_path / "runs" / "ssd_mamba2" / "metrics.jsonl").write_text("{}\n")
    (tmp_path / "empty").mkdir()
    paths = {"MISSING": str(tmp_path / "nothing"), "EMPTY": str(tmp_path / "empty")}
    argv = [paths.get(a, a) for a in argv]
    if "--runs" not in argv:
        argv += ["--runs", str(tmp_path / "runs")]
    line = refused(capsys, tmp_path, sample_efficiency.main, *argv, "--out", str(tmp_path / "out"))
    assert named in line and (not named.startswith("no runs") or argv[1] in line)
