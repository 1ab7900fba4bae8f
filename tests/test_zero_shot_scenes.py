"""zero_shot.py over scenes the paper has no rows for: each named scene is evaluated once, in the
order given, and its table sets the paper's columns to "--" instead of failing on the lookup."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

import common  # noqa: E402
import zero_shot  # noqa: E402
from conftest import smoke_config  # noqa: E402

from mjx_quad.checkpoint import write_config  # noqa: E402

NO_COLLISIONS = {"mean": None, "std": None, "n": 0}  # what evaluate reports on a scene without obstacles


def test_flat_and_rugged_tables(monkeypatch, tmp_path):
    run = tmp_path / "runs" / "ssd_mamba2"
    write_config(run, smoke_config("thin", "model.backbone=ssd_mamba2"))
    (run / "summary.json").write_text("{}")
    calls = []

    def fake_evaluate(run_dir, scene, episodes):
        calls.append((run_dir.name, scene, episodes))
        distance = {"flat": -13.28, "rugged": 10.43}[scene]
        one_seed = {"return": {"mean": 2.0 * distance, "std": 1.0}, "collision_times": NO_COLLISIONS,
                    "distance": {"mean": distance, "std": 0.5}, "fall_rate": {"mean": 0.03, "std": 0.0}}  # fmt: skip
        return {"per_seed": [one_seed], "summary": one_seed}

    monkeypatch.setattr(common, "evaluate_run", fake_evaluate)  # what zero_shot's evaluate_seeds calls per run
    out = zero_shot.main(["--runs", str(tmp_path / "runs"), "--scenes", "flat,rugged,flat", "--episodes", "3",
                          "--out", str(tmp_path / "out")])  # fmt: skip
    assert calls == [("ssd_mamba2", "flat", 3), ("ssd_mamba2", "rugged", 3)]
    flat = (out / "flat.md").read_text().splitlines()[-1]
    assert flat.split("|")[1:-1] == [" ssd_mamba2 ", " -26.56 +/- 1.00 ", " -- ", " -13.28 +/- 0.50 ", " 0.03 +/- 0.00 ",
                                     " -- ", " -- ", " -- "]  # fmt: skip
    rugged = (out / "rugged.md").read_text().splitlines()[-1]
    assert "601.62 +/- 289.57" in rugged and "11.31 +/- 4.94" in rugged  # the paper's SSD-Mamba2 row
    assert not (out / "sphere.md").exists()
