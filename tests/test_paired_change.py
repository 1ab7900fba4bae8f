"""experiments/paired_change.py: each run's distance change between two of its evaluations and a
group's one-sample t test of it, checked against figures computed by hand (Student's t with 2
degrees of freedom has the closed-form tail 1 - t / sqrt(2 + t^2)); bad input refused in one line
before anything is written."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

import paired_change  # noqa: E402

from mjx_quad.checkpoint import write_config  # noqa: E402
from mjx_quad.config import RunConfig, apply_overrides  # noqa: E402


def write_eval(run: Path, name: str, distance: float, **fields) -> None:
    m = {"mean": distance, "std": 1.0, "n": 8}
    per_seed = [{k: m for k in ("return", "collision_times", "distance", "spheres", "episode_length")}
                | {"fall_rate": {"mean": 0.5, "std": 0.0, "n": 1}}]  # fmt: skip
    evaluation = {"env": "thin", "episodes": 8, "steps": 999, "deterministic": True, "randomize": False,
                  "scene_overrides": [], "per_seed": per_seed, **fields}  # fmt: skip
    (run / f"eval_{name}.json").write_text(json.dumps(evaluation))


def make_run(root: Path, name: str, seed: int, before: float, after: float | None, overrides=(), **after_fields) -> None:
    run = root / name
    write_config(run, apply_overrides(RunConfig(), [f"train.seed={seed}", *overrides]))
    (run / "summary.json").write_text("{}")
    write_eval(run, "thin_cpu", before)
    if after is not None:
        write_eval(run, "thin_no_walls_cpu", after, **({"scene_overrides": ["env.scene.wall_y=0.0"]} | after_fields))


def rows(out: Path) -> dict[str, list[str]]:
    lines = (out / "w.md").read_text().splitlines()[2:]
    cells = [[c.strip() for c in line.split("|")[1:-1]] for line in lines]
    return {c[0]: c[1:] for c in cells}


def run_probe(tmp_path: Path, *groups: str) -> Path:
    argv = [str(tmp_path), "--from", "thin_cpu", "--to", "thin_no_walls_cpu", "--name", "w", "--out", str(tmp_path / "t")]
    return paired_change.main(argv + [a for g in groups for a in ("--group", g)])


def test_a_groups_mean_change_and_its_t_test(tmp_path, capsys):
    make_run(tmp_path, "a", 0, 10.0, 9.0)
    make_run(tmp_path, "b", 1, 10.0, 8.0, overrides=["model.compute_dtype=bfloat16"])  # another setting: allowed
    make_run(tmp_path, "c", 2, 10.0, 7.0)
    got = rows(run_probe(tmp_path, "abc=a,b,c", "ac=a,c"))
    t = -2.0 / (1.0 / np.sqrt(3))  # changes -1, -2, -3: mean -2, sample std 1
    assert got["abc"] == ["3", "10.00", "8.00", "-1.00, -2.00, -3.00", f"-2.00 +/- {np.std([1, 2, 3]):.2f}", "3 of 3",
                          f"{t:+.2f}", "2", f"{1 + t / np.sqrt(2 + t * t):.2g}"]  # fmt: skip
    # changes -1, -3: sample std sqrt(2), so t = -2 / (sqrt(2) / sqrt(2)); with 1 df, t is Cauchy
    assert got["ac"][4:] == ["-2.00 +/- 1.00", "2 of 2", "-2.00", "1", f"{1 - 2 / np.pi * np.arctan(2.0):.2g}"]
    assert "they differ in scene_overrides [] -> ['env.scene.wall_y=0.0']" in capsys.readouterr().out


@pytest.mark.parametrize("make_bad, named", [
    (lambda p: make_run(p, "b", 1, 10.0, None), "b: no --to evaluation eval_thin_no_walls_cpu.json"),
    (lambda p: make_run(p, "b", 1, 10.0, 8.0, episodes=16),
     "b: --from and --to differ in {'episodes': (8, 16), 'scene_overrides'"),
    (lambda p: None, "--group ab: no run 'b'"),
])  # fmt: skip
def test_bad_input_is_refused_before_anything_is_written(tmp_path, capsys, make_bad, named):
    make_run(tmp_path, "a", 0, 10.0, 9.0)
    make_bad(tmp_path)
    with pytest.raises(SystemExit):
        run_probe(tmp_path, "ab=a,b")
    err = capsys.readouterr().err.strip()
    assert named in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "t").exists()


def test_plot_draws_each_groups_changes_only_when_asked(tmp_path):
    make_run(tmp_path, "a", 0, 10.0, 9.0)
    make_run(tmp_path, "b", 1, 10.0, 10.0)
    make_run(tmp_path, "c", 2, 10.0, 7.0)
    out = run_probe(tmp_path, "ac=a,c", "bb=b,c")
    assert sorted(p.name for p in out.iterdir()) == ["w.csv", "w.md"]
    table = (out / "w.md").read_text()
    argv = [str(tmp_path), "--from", "thin_cpu", "--to", "thin_no_walls_cpu", "--name", "w", "--out", str(tmp_path / "t"), "--plot"]
    paired_change.main(argv + ["--group", "ac=a,c", "--group", "bb=b,c"])
    assert (out / "w.md").read_text() == table  # the table is the same with or without the figure
    from matplotlib.image import imread

    image = imread(out / "w.png")  # a readable PNG with something drawn on it
    assert image.ndim == 3 and image.shape[0] > 100 and image[..., :3].std() > 0.05
