"""Seed groups: one setting's seeds trained as several runs (runs/<backbone>/seeds_0-1, ...) pool into
the same tables and curves as one run of all of them would give, and mixed or overlapping groups are
refused. Checked against hand-computed figures, on hand-made run folders (no training)."""

from __future__ import annotations

import dataclasses
import gzip
import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

import common  # noqa: E402
from common import (  # noqa: E402
    backbone_runs,
    evaluate_seeds,
    learning_curves,
    seed_group_configs,
    seed_groups,
    total_seeds,
    train_setting,
)

from mjx_quad.checkpoint import write_config  # noqa: E402
from mjx_quad.config import RunConfig, apply_overrides  # noqa: E402


def _metric(mean, std=0.0, n=4):
    return {"mean": mean, "std": std, "n": n}


def make_group(folder: Path, first_seed: int, distances: list[float], steps=(100, 200, 300), overrides=(),
               gz=False) -> Path:  # fmt: skip
    """A finished run of len(distances) seeds from first_seed: config, summary, a metrics log whose
    return is 10 * seed + iteration, and a cached `thin` evaluation whose seed k moved distances[k]."""
    n = len(distances)
    config = apply_overrides(RunConfig(), [f"train.seed={first_seed}", f"train.num_seeds={n}", *overrides])
    write_config(folder, config)
    (folder / "summary.json").write_text(json.dumps({"env_steps": steps[-1]}))
    rows = [{"env_steps": s, "episodes": [1] * n, "episode/return": [10.0 * (first_seed + k) + i for k in range(n)],
             "episode/distance": [float(i)] * n, "episode/collisions": [0.0] * n} for i, s in enumerate(steps)]  # fmt: skip
    text = "".join(json.dumps(r) + "\n" for r in rows)
    if gz:
        (folder / "metrics.jsonl.gz").write_bytes(gzip.compress(text.encode()))
    else:
        (folder / "metrics.jsonl").write_text(text)
    per_seed = [{"return": _metric(d * 30), "collision_times": _metric(None, None, 0), "distance": _metric(d),
                 "spheres": _metric(0.0), "fall_rate": _metric(0.5, 0.0, 1), "episode_length": _metric(999.0)}
                for d in distances]  # fmt: skip
    # A committed result has no checkpoints: its cached evaluation is of step None, the latest there.
    (folder / "evaluations").mkdir()
    (folder / "evaluations" / "thin_4_episodes.json").write_text(json.dumps({"step": None, "per_seed": per_seed}))
    return folder


@pytest.fixture
def setting(tmp_path):
    """ssd_mamba2 seed 0 alone (logged every 100 steps, gzipped) and seeds 1-2 (every 50 steps)."""
    root = tmp_path / "runs" / "ssd_mamba2"
    make_group(root / "seeds_0-0", 0, [4.0], gz=True)
    make_group(root / "seeds_1-2", 1, [8.0, 12.0], steps=(50, 100, 150, 200, 250, 300))
    return root


def test_pooled_evaluation_is_the_spread_over_all_seeds(setting):
    result = evaluate_seeds(setting, "thin", 4)
    assert result["groups"] == ["seeds_0-0", "seeds_1-2"]
    distance = result["summary"]["distance"]
    assert distance["n"] == 3
    np.testing.assert_allclose([distance["mean"], distance["std"]], [8.0, np.std([4.0, 8.0, 12.0])])
    assert result["summary"]["collision_times"]["mean"] is None  # no seed collided: no figure, not 0
    assert total_seeds(seed_group_configs(setting)) == 3


def test_pooled_curves_keep_every_seed_on_the_steps_all_groups_logged(setting):
    steps, values = learning_curves(setting, "episode/return")
    np.testing.assert_array_equal(steps, [100, 200, 300])
    # seed 0 logged at 100, 200, 300 (rows 0-2); seeds 1-2 at 50, 100, ... (rows 1, 3, 5 are 100, 200, 300)
    np.testing.assert_array_equal(values, [[0, 11, 21], [1, 13, 23], [2, 15, 25]])


def test_one_run_of_all_seeds_is_its_own_only_group(tmp_path):
    run = make_group(tmp_path / "ssd_mamba2", 0, [1.0, 3.0])
    assert seed_groups(run) == [run]
    np.testing.assert_allclose(evaluate_seeds(run, "thin", 4)["summary"]["distance"]["mean"], 2.0)


def test_groups_may_differ_in_bookkeeping_and_in_fusing_the_two_networks(tmp_path):
    root = tmp_path / "ssd_mamba2"
    make_group(root / "a", 0, [1.0], overrides=["model.fused_actor_critic=True", "train.log_every=16"])
    make_group(root / "b", 1, [2.0, 3.0])
    assert [g.name for g in seed_groups(root)] == ["a", "b"]


@pytest.mark.parametrize("second, overrides, named", [
    (2, ["model.compute_dtype=bfloat16"], "model.compute_dtype='float32' vs 'bfloat16'"),
    (2, ["ppo.num_envs=4096"], "ppo.num_envs=2048 vs 4096"),
    (1, [], "share a seed"),
])  # fmt: skip
def test_mixed_or_overlapping_groups_are_refused_in_one_line(tmp_path, capsys, second, overrides, named):
    root = tmp_path / "ssd_mamba2"
    make_group(root / "seeds_0-1", 0, [1.0, 2.0])
    make_group(root / "other", second, [3.0], overrides=overrides)
    with pytest.raises(SystemExit) as e:
        seed_groups(root)
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and len(err.splitlines()) == 1 and named in err, err


def test_an_unfinished_group_is_refused(setting, capsys):
    (setting / "seeds_1-2" / "summary.json").unlink()
    with pytest.raises(SystemExit):
        evaluate_seeds(setting, "thin", 4)
    assert "no finished run at" in capsys.readouterr().err


def test_baselines_runs_folder_may_hold_seed_groups(setting):
    assert backbone_runs(setting.parent) == ["ssd_mamba2"]


def test_train_setting_plans_groups_of_k_seeds_and_reuses_finished_ones(tmp_path, monkeypatch):
    calls = []

    def fake_train_run(run_dir, scene, backbone, seeds, quick, frames=4, total_steps=None, extra=(), first_seed=0):
        calls.append((run_dir.name, seeds, first_seed))
        return run_dir

    monkeypatch.setattr(common, "train_run", fake_train_run)
    assert train_setting(tmp_path / "s", "thin", "ssd_mamba2", 5, 2, quick=True) == tmp_path / "s"
    assert calls == [("seeds_0-1", 2, 0), ("seeds_2-3", 2, 2), ("seeds_4-4", 1, 4)]
    calls.clear()
    train_setting(tmp_path / "t", "thin", "ssd_mamba2", 5, None, quick=True)
    assert calls == [("t", 5, 0)]  # one program of all seeds, as before


def test_config_fields_named_free_exist():
    # A renamed field would make GROUP_FREE_FIELDS silently stop excusing it.
    fields = {f.name for f in dataclasses.fields(RunConfig().model)}
    assert "fused_actor_critic" in fields and dataclasses.is_dataclass(RunConfig().train)


def test_sample_efficiency_pools_runs_side_by_side_into_one_curve(tmp_path, capsys):
    import sample_efficiency

    runs = tmp_path / "runs"
    make_group(runs / "bf16", 0, [4.0])
    make_group(runs / "bf16_seeds1-2", 1, [8.0, 12.0])
    make_group(runs / "other", 0, [1.0], overrides=["model.compute_dtype=bfloat16"])
    out = sample_efficiency.main(["--runs", str(runs), "--out", str(tmp_path / "se"), "--smooth", "1",
                                  "--pool", "bf16_3=bf16,bf16_seeds1-2"])  # fmt: skip
    rows = (out / "steps_to_threshold.md").read_text().splitlines()[2:]
    assert [r.split("|")[1].strip() for r in rows] == ["bf16_3", "other"]
    # Final return: the mean over the last tenth of rows (the last one here) of all three seeds:
    # seed 0 ends at 2, seeds 1-2 at 10 + 2 and 20 + 2.
    assert rows[0].split("|")[2].strip() == f"{(2 + 12 + 22) / 3:.2f}"
    with pytest.raises(SystemExit):
        sample_efficiency.main(["--runs", str(runs), "--out", str(tmp_path / "bad"), "--pool", "x=bf16,other"])
    assert "are different settings (model.compute_dtype='float32' vs 'bfloat16')" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
