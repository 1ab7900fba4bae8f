"""The seed pools that experiments/results/thin_training_24m/regenerate.sh hands to every table are
real pools: each names run folders that exist there, of one setting (the check the table scripts
make before reading anything), with distinct seeds (seed groups' own check), as many as the label
counts. A pool that went
stale (a run renamed, a seed pooled twice, a label left at the old count) would otherwise surface
only when someone remakes the tables, as a one-line error or, worse, a mislabelled row."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

import common  # noqa: E402

RESULTS = ROOT / "experiments" / "results" / "thin_training_24m"
SCRIPT = RESULTS / "regenerate.sh"
POOLS = dict(common.pool_spec(spec) for spec in re.findall(r"--pool (\S+?)\"", SCRIPT.read_text()))
RUNS = sorted(p.name for p in RESULTS.iterdir() if (p / "config.json").exists())


def test_the_script_parses_and_names_its_pools():
    subprocess.run(["bash", "-n", str(SCRIPT)], check=True)
    assert {"ssd_mamba2_9_seeds", "ssd_mamba2_frames8_3_seeds", "transformer_6_seeds"} <= POOLS.keys(), sorted(POOLS)


@pytest.mark.parametrize("label", sorted(POOLS))
def test_each_pool_is_one_setting_with_distinct_seeds_as_many_as_its_label_says(label):
    members = POOLS[label]
    # each named run exists, once; one setting; no seed in common (the tables' own check)
    common.check_pools([(label, members)], RESULTS, RUNS)
    configs = {run: common.finished_run_config(RESULTS, RESULTS / run) for run in members}
    count = re.search(r"_(\d+)_seeds$", label)
    assert count and int(count.group(1)) == common.total_seeds(configs), (label, common.total_seeds(configs))
