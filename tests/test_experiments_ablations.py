"""Every paper experiment runs end to end in --quick mode (tiny CPU runs), writing its tables and
figures: the scripts cannot rot. (Frames, selectivity, complexity.)"""

from __future__ import annotations

import json

import pytest

pytestmark = pytest.mark.slow  # `results` (conftest) puts experiments/ on the path


def test_frame_ablation(results):
    import frame_ablation

    out = frame_ablation.main(["--quick", "--out", str(results / "frames")])
    rows = (out / "frames.md").read_text().splitlines()
    assert len(rows) == 4 and rows[2].startswith("| 4 |") and "537.67" in rows[2]


def test_selectivity_heatmaps(results):
    import selectivity

    run = results / "frames" / "runs" / "frames4"
    out = selectivity.main(["--quick", "--checkpoint", str(run), "--out", str(results / "sel")])
    summary = json.loads((out / "selectivity.json").read_text())
    assert {"layer_0/dt", "layer_1/gate"} <= set(summary)
    assert (out / "selectivity.png").stat().st_size > 1000


def test_complexity_table(results):
    import complexity_table

    out = complexity_table.main(["--quick", "--out", str(results / "complexity")])
    text = (out / "models.md").read_text()
    assert "342,940" in text and "ssd_mamba2" in text
    assert "mamba2_chunked" in (out / "scaling.md").read_text()
