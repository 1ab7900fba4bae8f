"""The experiments read a run's metrics log whether it is `metrics.jsonl` (as `train` writes it) or
`metrics.jsonl.gz` (as the committed results keep it), and the committed logs are whole runs."""

from __future__ import annotations

import gzip
import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

from common import learning_curves, metrics_log  # noqa: E402

# Two seeds over two iterations; seed 1 ends no episode in the first.
ROWS = [
    {"iteration": 1, "env_steps": 100, "episode/return": [1.0, 2.0], "episodes": [1, 0]},
    {"iteration": 2, "env_steps": 200, "episode/return": [3.0, 4.0], "episodes": [1, 2]},
]
TEXT = "".join(json.dumps(r) + "\n" for r in ROWS)


@pytest.mark.parametrize("name", ["metrics.jsonl", "metrics.jsonl.gz"])
def test_learning_curves_read_plain_and_gzipped_logs_alike(tmp_path, name):
    data = gzip.compress(TEXT.encode()) if name.endswith(".gz") else TEXT.encode()
    (tmp_path / name).write_bytes(data)
    assert metrics_log(tmp_path) == tmp_path / name
    steps, raw = learning_curves(tmp_path, "episode/return")
    np.testing.assert_array_equal(steps, [100, 200])
    np.testing.assert_array_equal(raw, [[1.0, np.nan], [3.0, 4.0]])
    # Trailing window of 2, weighted by episodes: seed 0 (1*1 + 3*1) / 2, seed 1 (4*2) / 2.
    _, smooth = learning_curves(tmp_path, "episode/return", smooth=2)
    np.testing.assert_array_equal(smooth, [[1.0, np.nan], [2.0, 4.0]])


def test_a_folder_without_a_log_is_refused(tmp_path, capsys):
    assert metrics_log(tmp_path) is None
    with pytest.raises(SystemExit):
        learning_curves(tmp_path)
    assert "no metrics.jsonl or metrics.jsonl.gz" in capsys.readouterr().err


def test_committed_24m_logs_cover_their_whole_budget():
    runs = ROOT / "experiments/results/thin_training_24m"
    logs = {d.name: metrics_log(d) for d in sorted(runs.iterdir()) if d.is_dir()}
    assert logs and all(logs.values()), logs
    for name, log in logs.items():
        summary = json.loads((log.parent / "summary.json").read_text())
        steps, _ = learning_curves(log.parent)
        assert steps[-1] == summary["env_steps"], name  # not cut short by the compression
        assert np.all(np.diff(steps) > 0), name
