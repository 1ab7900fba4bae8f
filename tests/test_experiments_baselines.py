"""Every paper experiment runs end to end in --quick mode (tiny CPU runs), writing its tables and
figures: the scripts cannot rot. (Baselines, zero-shot, sample efficiency.)"""

from __future__ import annotations

import json

import pytest

pytestmark = pytest.mark.slow  # `results` (conftest) puts experiments/ on the path


def test_baselines_then_zero_shot_then_sample_efficiency(results):
    import baselines
    import sample_efficiency
    import zero_shot

    out = baselines.main(["--quick", "--out", str(results / "baselines")])
    table = (out / "thin.md").read_text()
    assert "ssd_mamba2" in table and "proprio_only" in table and "537.67" in table  # ours beside the paper's
    assert (out / "learning_curves.png").stat().st_size > 1000
    summary = json.loads((out / "thin.json").read_text())
    assert set(summary) == {"ssd_mamba2", "proprio_only"} and summary["ssd_mamba2"]["return"]["n"] == 2

    zs = zero_shot.main(["--quick", "--runs", str(out / "runs"), "--out", str(results / "zero_shot")])
    assert (zs / "rugged.md").exists() and (zs / "sphere.md").exists()

    se = sample_efficiency.main(["--quick", "--runs", str(out / "runs"), "--out", str(results / "se")])
    assert (se / "return_vs_steps.png").exists() and "final return" in (se / "steps_to_threshold.md").read_text()
