"""Every paper experiment runs end to end in --quick mode (tiny CPU runs), writing its tables and
figures: the scripts cannot rot. (Baselines, then what reuses their runs: zero-shot, sample
efficiency, the frame ablation's 4-frame row, selectivity.) One module, so one worker runs them in
order and the runs are trained once."""

from __future__ import annotations

import json
import shutil

import pytest

pytestmark = pytest.mark.slow  # `results` (conftest) puts experiments/ on the path


def test_baselines_then_zero_shot_then_sample_efficiency(results):
    import baselines
    import sample_efficiency
    import zero_shot

    # Its 2 seeds as seed groups of 1 (the frame ablation below trains one program of 2): the tables
    # downstream pool the groups.
    out = baselines.main(["--quick", "--seeds-per-run", "1", "--out", str(results / "baselines")])
    assert sorted(d.name for d in (out / "runs" / "ssd_mamba2").iterdir()) == ["seeds_0-0", "seeds_1-1"]
    table = (out / "thin.md").read_text()
    assert "ssd_mamba2" in table and "537.67" in table  # ours beside the paper's
    assert (out / "learning_curves.png").stat().st_size > 1000
    summary = json.loads((out / "thin.json").read_text())
    assert set(summary) == {"ssd_mamba2"} and summary["ssd_mamba2"]["return"]["n"] == 2
    per_group = [json.loads(next((out / "runs" / "ssd_mamba2" / g / "evaluations").iterdir()).read_text())
                 for g in ("seeds_0-0", "seeds_1-1")]  # fmt: skip
    means = [r["per_seed"][0]["distance"]["mean"] for r in per_group]
    assert summary["ssd_mamba2"]["distance"]["mean"] == pytest.approx(sum(means) / 2)

    zs = zero_shot.main(["--quick", "--runs", str(out / "runs"), "--out", str(results / "zero_shot")])
    assert (zs / "rugged.md").exists() and (zs / "sphere.md").exists()

    se = sample_efficiency.main(["--quick", "--runs", str(out / "runs"), "--out", str(results / "se")])
    assert (se / "return_vs_steps.png").exists() and "final return" in (se / "steps_to_threshold.md").read_text()


def test_frame_ablation_reuses_the_baseline_run_and_selectivity_maps_it(results):
    import frame_ablation
    import selectivity

    runs = results / "baselines" / "runs"
    out = frame_ablation.main(["--quick", "--runs", str(runs), "--out", str(results / "frames")])
    rows = (out / "frames.md").read_text().splitlines()
    assert len(rows) == 4 and rows[2].startswith("| 4 |") and "537.67" in rows[2] and rows[3].startswith("| 2 |")
    assert not (out / "runs" / "frames4").exists()  # reused, not trained again
    # ... and its evaluation too (kept in the run): the same figures as the baselines table's.
    baseline = json.loads((results / "baselines" / "thin.json").read_text())["ssd_mamba2"]
    assert json.loads((out / "frames.json").read_text())["4"]["thin"] == baseline
    shutil.copytree(out / "runs" / "frames2", results / "swapped" / "ssd_mamba2")  # not a 4-frame run
    with pytest.raises(SystemExit, match="frames, seeds\\) = \\('ssd_mamba2', 'thin', 2, 2\\); need \\('ssd_mamba2', 'thin', 4, 2\\)"):
        frame_ablation.main(["--quick", "--runs", str(results / "swapped"), "--out", str(results / "bad")])

    out = selectivity.main(["--quick", "--checkpoint", str(runs / "ssd_mamba2" / "seeds_0-0"), "--out", str(results / "sel")])
    summary = json.loads((out / "selectivity.json").read_text())
    assert {"layer_0/dt", "layer_1/gate"} <= set(summary)
    assert (out / "selectivity.png").stat().st_size > 1000
