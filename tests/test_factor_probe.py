"""experiments/factor_probe.py: each run's distance under several evaluation conditions, pooled over
layout sets, and its change from the baseline in standard errors of the difference; checked against
figures computed by hand from raw episodes, and conditions that differ in more than the
randomisation refused in one line."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

import factor_probe  # noqa: E402

from mjx_quad.checkpoint import write_config  # noqa: E402
from mjx_quad.config import RunConfig  # noqa: E402
from mjx_quad.evaluate import _mean_std  # noqa: E402


def write_evaluation(run: Path, name: str, distances, eval_seed: int, randomize_only=None, **fields) -> None:
    d = _mean_std(np.asarray(distances, float))
    per_seed = {k: d for k in ("return", "distance", "spheres", "episode_length", "collision_times")}
    per_seed["fall_rate"] = _mean_std([0.5])
    (run / f"eval_{name}.json").write_text(json.dumps({
        "env": "thin", "episodes": len(distances), "steps": 999, "deterministic": True,
        "randomize": randomize_only is not None, "randomize_only": randomize_only, "scene_overrides": [],
        "eval_seed": eval_seed, "seeds": 1, "per_seed": [per_seed], **fields}))  # fmt: skip


def make_run(root: Path, name: str) -> Path:
    run = root / name
    write_config(run, RunConfig())
    (run / "summary.json").write_text("{}")
    return run


def table_rows(out: Path, name: str) -> dict[str, list[str]]:
    lines = (out / f"{name}.md").read_text().splitlines()[2:]
    cells = [[c.strip() for c in line.split("|")[1:-1]] for line in lines]
    return {c[0]: c[1:] for c in cells}


CONDITIONS = ["--condition", "nominal=nom+nom1", "--condition", "latency=lat+lat1"]
# Two single conditions and their pair, for the interaction tests.
PAIR_CONDITIONS = ["--condition", "nominal=nom", "--condition", "latency=lat", "--condition", "PD=pd", "--condition", "both=lat_pd"]


def test_changes_are_in_standard_errors_of_the_pooled_episodes(tmp_path):
    rng = np.random.default_rng(0)
    raw = {}
    for run_name, shift in (("slow", 0.0), ("fast", 6.0)):
        run = make_run(tmp_path, run_name)
        for name, seed, only, mean in (("nom", 1234, None, 5.0), ("nom1", 1, None, 5.0), ("lat", 1234, ["latency"], 7.0),
                                       ("lat1", 1, ["latency"], 7.0)):  # fmt: skip
            raw[run_name, name] = rng.normal(mean + shift, 3.0, 16 if name.endswith("1") else 8)
            write_evaluation(run, name, raw[run_name, name], seed, only)
    make_run(tmp_path, "unprobed")  # no evaluations: listed, no row
    out = factor_probe.main([str(tmp_path), *CONDITIONS, "--name", "t", "--out", str(tmp_path / "t")])
    rows = table_rows(out, "t")
    assert list(rows) == ["fast", "slow"]  # longest baseline distance first
    for run_name in ("fast", "slow"):
        nominal = np.concatenate([raw[run_name, "nom"], raw[run_name, "nom1"]])
        latency = np.concatenate([raw[run_name, "lat"], raw[run_name, "lat1"]])
        se0, se1 = nominal.std() / math.sqrt(24), latency.std() / math.sqrt(24)
        change = latency.mean() - nominal.mean()
        assert rows[run_name] == [f"{nominal.mean():.2f} ({se0:.2f})", f"{latency.mean():.2f} ({se1:.2f})",
                                  f"{change:+.2f} ({change / math.hypot(se0, se1):+.1f})"]  # fmt: skip
    assert (out / "t.csv").read_text().splitlines()[0] == "run,nominal: m (s.e.),latency: m (s.e.),latency: change (in s.e.)"


@pytest.mark.parametrize("field, value, named", [
    ("episodes", 9, "conditions nominal and latency were evaluated differently (episodes=24 vs 25)"),
    ("deterministic", False, "(deterministic=True vs False)"),
    ("eval_seed", 7, "(eval_seed=[1, 1234] vs [1, 7])"),
    ("env", "rugged", "(env='thin' vs 'rugged')"),
])  # fmt: skip
def test_conditions_that_differ_in_more_than_the_randomisation_are_refused(tmp_path, capsys, field, value, named):
    run = make_run(tmp_path, "a")
    write_evaluation(run, "nom", [1.0] * 8, 1234)
    write_evaluation(run, "nom1", [1.0] * 16, 1)
    changed = {field: value} if field in ("deterministic", "env") else {}  # on both of latency's files
    write_evaluation(run, "lat", [1.0] * (9 if field == "episodes" else 8), value if field == "eval_seed" else 1234,
                     ["latency"], **changed)  # fmt: skip
    write_evaluation(run, "lat1", [1.0] * 16, 1, ["latency"], **changed)
    with pytest.raises(SystemExit) as e:
        factor_probe.main([str(tmp_path), *CONDITIONS, "--name", "t", "--out", str(tmp_path / "t")])
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and len(err.splitlines()) == 1 and named in err, err
    assert not (tmp_path / "t").exists()


@pytest.mark.parametrize("argv, named", [
    (["--condition", "nominal=nom"], "need two or more"),
    (["--condition", "a=nom", "--condition", "a=nom"], "need two or more, each once"),
    (["--condition", "nominal"], "expected LABEL=EVAL"),
    (["--condition", "a=nom", "--condition", "b=../x"], "expected LABEL=EVAL"),
    (["--condition", "a=nom", "--condition", "b=missing"], "no run has the files of every condition (a, b)"),
    (["--condition", "a=nom", "--condition", "b=two_seeds"], "condition b holds 2 seeds"),
])  # fmt: skip
def test_bad_input_is_refused_before_anything_is_written(tmp_path, capsys, argv, named):
    run = make_run(tmp_path, "a")
    write_evaluation(run, "nom", [1.0, 2.0], 1234)
    write_evaluation(run, "two_seeds", [1.0, 2.0], 1234, ["latency"])
    two = json.loads((run / "eval_two_seeds.json").read_text())
    (run / "eval_two_seeds.json").write_text(json.dumps({**two, "seeds": 2, "per_seed": two["per_seed"] * 2}))
    with pytest.raises(SystemExit):
        factor_probe.main([str(tmp_path), *argv, "--name", "t", "--out", str(tmp_path / "t")])
    assert named in capsys.readouterr().err
    assert not (tmp_path / "t").exists()


def test_a_condition_must_randomise_the_same_factors_in_every_run(tmp_path, capsys):
    for name, only in (("a", ["latency"]), ("b", ["kp", "kd"])):
        run = make_run(tmp_path, name)
        write_evaluation(run, "nom", [1.0, 2.0], 1234)
        write_evaluation(run, "probe", [1.0, 2.0], 1234, only)
    with pytest.raises(SystemExit):
        factor_probe.main([str(tmp_path), "--condition", "n=nom", "--condition", "p=probe", "--name", "t", "--out", str(tmp_path / "t")])
    assert "b: condition p randomised kp,kd, other runs latency" in capsys.readouterr().err
    assert not (tmp_path / "t").exists()


def test_an_interaction_is_the_pairs_change_less_its_two_parts_in_pooled_standard_errors(tmp_path):
    rng = np.random.default_rng(1)
    run = make_run(tmp_path, "a")
    raw = {}
    for name, only, mean in (("nom", None, 9.0), ("lat", ["latency"], 12.0), ("pd", ["kp", "kd"], 10.0),
                             ("lat_pd", ["latency", "kp", "kd"], 8.0)):  # fmt: skip
        raw[name] = rng.normal(mean, 3.0, 24)
        write_evaluation(run, name, raw[name], 1234, only)
    argv = [str(tmp_path), *PAIR_CONDITIONS, "--interaction", "latency,PD,both", "--name", "t", "--out", str(tmp_path / "t")]
    out = factor_probe.main(argv)
    means = {k: v.mean() for k, v in raw.items()}
    ses = {k: v.std() / math.sqrt(len(v)) for k, v in raw.items()}
    by_hand = means["lat_pd"] - means["lat"] - means["pd"] + means["nom"]
    se = math.sqrt(sum(s * s for s in ses.values()))
    assert abs(by_hand - (8.0 - 12.0 - 10.0 + 9.0)) < 3.0  # the drawn means, give or take the noise
    assert table_rows(out, "t")["a"][-1] == f"{by_hand:+.2f} ({by_hand / se:+.1f})"
    assert (out / "t.csv").read_text().splitlines()[0].endswith(",latency x PD: m (in s.e.)")


@pytest.mark.parametrize("interaction, pair_factors, named", [
    ("latency,PD,both", ["latency", "kp"], "both randomised latency,kp, not latency and kp,kd together"),
    ("latency,PD,nominal", ["latency", "kp", "kd"], "'nominal' is not a condition after the baseline (latency, PD, both)"),
    ("latency,PD,nope", ["latency", "kp", "kd"], "'nope' is not a condition after the baseline"),
    ("latency,PD", ["latency", "kp", "kd"], "expected A,B,AB"),
])  # fmt: skip
def test_a_bad_interaction_is_refused_in_one_line_before_anything_is_written(tmp_path, capsys, interaction, pair_factors, named):
    run = make_run(tmp_path, "a")
    for name, only in (("nom", None), ("lat", ["latency"]), ("pd", ["kp", "kd"]), ("lat_pd", pair_factors)):
        write_evaluation(run, name, [1.0, 3.0], 1234, only)
    with pytest.raises(SystemExit):
        factor_probe.main([str(tmp_path), *PAIR_CONDITIONS, "--interaction", interaction, "--name", "t", "--out", str(tmp_path / "t")])
    err = capsys.readouterr().err.strip()
    assert named in err.splitlines()[-1], err  # the last line (argparse prints its usage above it)
    assert not (tmp_path / "t").exists()
