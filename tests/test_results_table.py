"""experiments/results_table.py builds the README tables from saved `evaluate --json` files: rows
checked against hand-computed figures, seeds of one setting pooled as one program would report them,
and pools of different settings, differently evaluated runs, a run named twice or runs sharing a
seed refused in one line."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

import results_table  # noqa: E402

from mjx_quad.checkpoint import write_config  # noqa: E402
from mjx_quad.config import RunConfig, apply_overrides  # noqa: E402


def _m(mean, std=1.0, n=8):
    return {"mean": mean, "std": std, "n": n}


def make_run(root: Path, name: str, distances: list[float], overrides=(), evaluation=None, collided=8) -> Path:
    run = root / name
    write_config(run, apply_overrides(RunConfig(), [f"train.num_seeds={len(distances)}", *overrides]))
    (run / "summary.json").write_text("{}")
    per_seed = [{"return": _m(10 * d), "collision_times": _m(5.0, 2.0, collided), "distance": _m(d, 0.5),
                 "spheres": _m(1.0), "fall_rate": _m(0.25, 0.0, 1), "episode_length": _m(400.0)} for d in distances]  # fmt: skip
    result = {"env": "thin", "episodes": 8, "steps": 999, "deterministic": True, "randomize": False,
              "per_seed": per_seed, **(evaluation or {})}  # fmt: skip
    (run / "eval_thin_cpu.json").write_text(json.dumps(result))
    return run


def table_rows(out: Path, name: str = "thin_cpu") -> dict[str, list[str]]:
    lines = (out / f"{name}.md").read_text().splitlines()[2:]
    cells = [[c.strip() for c in line.split("|")[1:-1]] for line in lines]
    return {c[0]: c[1:] for c in cells}


def test_one_row_per_run_and_a_pooled_row_over_their_seeds(tmp_path):
    make_run(tmp_path, "a", [4.0], collided=5)  # one seed: 5 of its 8 episodes collided
    make_run(tmp_path, "b", [8.0, 12.0], overrides=["train.seed=1"])
    (tmp_path / "not_a_run").mkdir()
    out = results_table.main([str(tmp_path), "--eval", "thin_cpu", "--pool", "ab=a,b", "--out", str(tmp_path / "t")])
    rows = table_rows(out)
    assert list(rows) == ["a", "b", "**ab**"]
    assert rows["a"][:4] == ["1 x 8", "40.00 +/- 1.00", "5.00 +/- 2.00 (5 of 8)", "4.00 +/- 0.50"]
    # Over seeds the spread is that of the seed means: b's 8 and 12 m, then a's, b's three.
    assert rows["b"][3] == "10.00 +/- 2.00"
    assert rows["**ab**"][0] == "3 x 8"
    assert rows["**ab**"][3] == f"8.00 +/- {np.std([4.0, 8.0, 12.0]):.2f}"
    assert rows["**ab**"][-1] == "eval_thin_cpu.json + eval_thin_cpu.json"
    assert not (out / "thin_cpu.png").exists()  # only with --plot
    results_table.main([str(tmp_path), "--eval", "thin_cpu", "--pool", "ab=a,b", "--out", str(out), "--plot"])
    assert (out / "thin_cpu.png").stat().st_size > 5000


def test_the_first_named_file_a_run_has_is_used(tmp_path):
    make_run(tmp_path, "a", [4.0])
    (tmp_path / "a" / "eval_thin_cpu.json").rename(tmp_path / "a" / "eval_thin.json")
    out = results_table.main([str(tmp_path), "--eval", "thin_cpu,thin", "--out", str(tmp_path / "t")])
    assert table_rows(out)["a"][-1] == "eval_thin.json"


@pytest.mark.parametrize("second, evaluation, named", [
    (["model.compute_dtype=bfloat16"], None, "model.compute_dtype='float32' vs 'bfloat16'"),
    ([], {"episodes": 16}, "evaluated differently (episodes=8 vs 16)"),
    ([], {"scene_overrides": ["env.scene.wall_y=0.0"]}, "scene_overrides=[] vs ['env.scene.wall_y=0.0']"),
    ([], {"randomize_only": ["latency"]}, "randomize_only=None vs ['latency']"),
])  # fmt: skip
def test_a_pool_of_different_settings_or_evaluations_is_refused(tmp_path, capsys, second, evaluation, named):
    make_run(tmp_path, "a", [4.0])  # written before scene overrides and randomize_only existed: read as [], None
    make_run(tmp_path, "b", [8.0], overrides=[*second, "train.seed=1"], evaluation=evaluation)
    with pytest.raises(SystemExit) as e:
        results_table.main([str(tmp_path), "--eval", "thin_cpu", "--pool", "ab=a,b", "--out", str(tmp_path / "t")])
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and len(err.splitlines()) == 1 and named in err, err
    assert not (tmp_path / "t").exists()


@pytest.mark.parametrize("argv, named", [
    (["--pool", "ab=a,zz"], "no run 'zz'"),
    (["--pool", "ab=a"], "two runs or more"),
    (["--pool", "aa=a,a"], "run 'a' is named twice"),
    (["--pool", "ac=a,c"], "a (seeds 0-0) and c (seeds 0-0) share a seed"),
    (["--eval", "rugged_cpu"], "no run has any of eval_{rugged_cpu}.json"),
    (["--name", "../escape"], "--name '../escape': a plain file name is expected"),
    (["--eval", "thin_cpu,../a/eval_thin_cpu"], "--eval '../a/eval_thin_cpu': a plain file name is expected"),
])  # fmt: skip
def test_bad_input_is_refused_before_anything_is_written(tmp_path, capsys, argv, named):
    make_run(tmp_path, "a", [4.0])
    make_run(tmp_path, "c", [6.0])  # seed 0 too: a copy of a's setting and seed
    args = [str(tmp_path), "--out", str(tmp_path / "t"), *argv]
    if "--eval" not in argv:
        args += ["--eval", "thin_cpu"]
    with pytest.raises(SystemExit):
        results_table.main(args)
    assert named in capsys.readouterr().err
    assert not (tmp_path / "t").exists() and not (tmp_path / "escape.md").exists()


def test_the_committed_three_seed_row():
    # The README's shared trunk + bf16 row over seeds 0-2, from the committed CPU evaluations.
    runs = ROOT / "experiments/results/thin_training_24m"
    per_seed = [s for r in ("ssd_mamba2_shared_bf16", "ssd_mamba2_shared_bf16_seeds1-2")
                for s in json.loads((runs / r / "eval_thin_cpu.json").read_text())["per_seed"]]  # fmt: skip
    distances = [s["distance"]["mean"] for s in per_seed]
    row = results_table.row("x", results_table.summary_over_seeds(per_seed), len(per_seed), 64, "f")
    assert row[4] == f"{np.mean(distances):.2f} +/- {np.std(distances):.2f}" == "10.97 +/- 2.79"


def test_evaluations_on_other_layouts_pool_their_episodes(tmp_path):
    # Two evaluations of one policy on other layouts (evaluate --eval-seed), written from raw
    # episodes; the pooled row must be the statistics of all the episodes at once.
    from mjx_quad.evaluate import _mean_std

    rng = np.random.default_rng(0)
    raw = [{"distance": rng.normal(10, 4, n), "collisions": rng.integers(0, 3, n) * rng.integers(0, 90, n),
            "fell": rng.random(n) < 0.4} for n in (8, 24)]  # fmt: skip
    run = make_run(tmp_path, "a", [0.0])
    for name, r, seed in (("thin_cpu", raw[0], 1234), ("thin_cpu_layouts1", raw[1], 1)):
        c = r["collisions"]
        per_seed = {k: _mean_std(r["distance"]) for k in ("return", "distance", "spheres", "episode_length")}
        per_seed |= {"collision_times": _mean_std(c[c > 0]), "fall_rate": _mean_std([r["fell"].mean()])}
        (run / f"eval_{name}.json").write_text(json.dumps({
            "env": "thin", "episodes": len(c), "steps": 999, "deterministic": True, "randomize": False,
            "eval_seed": seed, "seeds": 1, "per_seed": [per_seed]}))  # fmt: skip
    out = results_table.main([str(tmp_path), "--eval", "thin_cpu+thin_cpu_layouts1", "--name", "t", "--out", str(tmp_path / "t")])
    got = table_rows(out, "t")["a"]
    d = np.concatenate([r["distance"] for r in raw])
    c = np.concatenate([r["collisions"] for r in raw])
    fell = np.concatenate([r["fell"] for r in raw])
    assert got[0] == "1 x 32"
    assert got[3] == f"{d.mean():.2f} +/- {d.std():.2f}"
    assert got[2].startswith(f"{c[c > 0].mean():.2f} +/- {c[c > 0].std():.2f} ({(c > 0).sum()} of 32)")
    assert got[5] == f"{fell.mean():.2f}"
    assert got[-1] == "eval_thin_cpu.json+eval_thin_cpu_layouts1.json"


def test_layouts_pooled_twice_or_evaluated_differently_are_refused(tmp_path, capsys):
    run = make_run(tmp_path, "a", [4.0])  # eval_thin_cpu.json from before the layouts' seed was saved
    twin = json.loads((run / "eval_thin_cpu.json").read_text())
    (run / "eval_again.json").write_text(json.dumps({**twin, "eval_seed": 1234}))
    (run / "eval_stochastic.json").write_text(json.dumps({**twin, "eval_seed": 1, "deterministic": False}))
    for name, named in (("thin_cpu+again", "share the layouts' seed 1234"), ("thin_cpu+stochastic", "(deterministic)")):
        with pytest.raises(SystemExit):
            results_table.main([str(tmp_path), "--eval", name, "--name", "t", "--out", str(tmp_path / "t")])
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and named in err, err
    assert not (tmp_path / "t").exists()


def test_compare_gives_welchs_t_test_over_seed_means(tmp_path):
    # Two seeds each, equal variances: Welch's df is exactly 2, where Student's t has the closed-form
    # tail P(|T| >= t) = 1 - t / sqrt(2 + t^2).
    make_run(tmp_path, "a", [0.0, 2.0])
    make_run(tmp_path, "b", [3.0, 5.0], overrides=["train.seed=2"])
    out = results_table.main([str(tmp_path), "--eval", "thin_cpu", "--compare", "a,b", "--out", str(tmp_path / "t")])
    lines = (out / "thin_cpu_compare.md").read_text().splitlines()[2:]
    rows = {c[2]: c for c in ([x.strip() for x in line.split("|")[1:-1]] for line in lines)}
    t = 3.0 / np.sqrt(1.0 + 1.0)  # (4 - 1) / sqrt(s_a^2/2 + s_b^2/2), both sample variances 2
    assert rows["Distance Moved (m)"] == ["a", "b", "Distance Moved (m)", "2", "2", "1.00 +/- 1.00", "4.00 +/- 1.00",
                                          "+3.00", f"+{t:.2f}", "2.0", f"{1 - t / np.sqrt(2 + t * t):.2g}"]  # fmt: skip
    assert rows["Return"][7:] == ["+30.00", f"+{t:.2f}", "2.0", rows["Distance Moved (m)"][-1]]  # return = 10 x distance
    assert rows["Collision Times"][5:] == ["5.00 +/- 0.00", "5.00 +/- 0.00", "+0.00", "--", "--", "--"]  # no spread: no test


def test_welch_p_matches_the_t_tables():
    # Six seeds each of equal spread: df = 2 (6 - 1) = 10, whose two-sided 5 % point is t = 2.228139.
    x = np.arange(6.0)
    shift = 2.228139 * np.sqrt(2 * np.var(x, ddof=1) / 6)
    t, df, p = results_table.welch_test(list(x), list(x + shift))
    assert (round(t, 5), df) == (2.22814, 10.0) and abs(p - 0.05) < 1e-5
    # Unequal spreads and sizes: the Welch-Satterthwaite df, by hand.
    t, df, _ = results_table.welch_test([1.0, 2.0, 3.0, 4.0], [2.0, 6.0])  # squared standard errors 5/12 and 4
    assert np.isclose(t, 1.5 / np.sqrt(5 / 12 + 4)) and np.isclose(df, (5 / 12 + 4) ** 2 / ((5 / 12) ** 2 / 3 + 16))


@pytest.mark.parametrize("compare, named", [
    ("a,zz", "--compare a,zz: no row 'zz'"),
    ("a,c", "--compare a,c: c is one seed"),
    ("a,a", "expected A,B (two different rows"),
    ("a,d", "--compare a,d: a and d were evaluated differently (episodes=8 vs 16)"),
])  # fmt: skip
def test_bad_comparisons_are_refused_before_anything_is_written(tmp_path, capsys, compare, named):
    make_run(tmp_path, "a", [4.0, 5.0])
    make_run(tmp_path, "c", [6.0], overrides=["train.seed=2"])
    make_run(tmp_path, "d", [6.0, 7.0], overrides=["train.seed=3"], evaluation={"episodes": 16})
    with pytest.raises(SystemExit):
        results_table.main([str(tmp_path), "--eval", "thin_cpu", "--compare", compare, "--out", str(tmp_path / "t")])
    err = capsys.readouterr().err.strip().splitlines()
    assert named in err[-1] and (len(err) == 1 or err[0].startswith("usage:")), err  # argparse prints its usage first
    assert not (tmp_path / "t").exists()
