"""`python -m mjx_quad.bench` at tiny CPU sizes: records carry what the suite promises, and
`bench report` sets the targets beside them."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mjx_quad import perf


def _bench(*args, cwd):
    return subprocess.run([sys.executable, "-m", "mjx_quad.bench", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600)  # fmt: skip


@pytest.mark.slow  # compiles the depth programs of ours and of vmap(mjx.ray) (~1.5 min of CPU)
def test_depth_suite_pairs_ours_with_mjx_ray_and_report_rates_them(tmp_path):
    out = tmp_path / "b.jsonl"
    ran = _bench("depth", "--quick", "--scenes", "thin", "--out", str(out), cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    records = [json.loads(line) for line in out.read_text().splitlines()]
    ours, baseline = records
    assert ours["name"] == "depth/thin/ours" and baseline["name"] == "depth/thin/vmap(mjx.ray)"
    for rec in records:
        assert rec["device"].startswith("CPU") and rec["unit"] == "frames/s" and rec["figure"] > 0
        assert rec["compile_s"] >= 0 and rec["date"].count("-") == 2
    assert abs(baseline["ratio_ours_over_baseline"] - ours["figure"] / baseline["figure"]) < 1e-6 * ours["figure"]
    md = tmp_path / "report.md"
    ran = _bench("report", str(out), "--md", str(md), cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    table = md.read_text()
    assert "| depth/thin/ours | 4 |" in table and "| >= 1M frames/s | missed |" in table  # 4 CPU envs
    assert not list(tmp_path.glob("*.partial"))
    missing = _bench("report", str(tmp_path / "nope.jsonl"), cwd=tmp_path)
    assert missing.returncode == 2 and "not found" in missing.stderr.strip().splitlines()[-1]
    # An override after the options reaches the config (not argparse), and a bad one is one line.
    bad = _bench("depth", "--quick", "--scenes", "thin", "env.depth.nope=1", cwd=tmp_path)
    assert bad.returncode == 2 and "unknown config field 'env.depth.nope'" in bad.stderr.strip().splitlines()[-1]


def test_report_applies_each_target_and_its_bound():
    base = {"device": "NVIDIA H100 80GB HBM3", "date": "2026-12-14", "unit": "x"}
    cases = [
        ({"name": "env/thin/physics", "batch": 4096, "figure": 250_000}, ["met"]),
        ({"name": "env/thin/physics", "batch": 1024, "figure": 250_000}, []),  # target is for 4096+ envs
        ({"name": "depth/rugged/ours", "batch": 4096, "figure": 499_999}, ["missed"]),
        ({"name": "train/thin/ssd_mamba2", "batch": 2048, "figure": 1.2e5, "compile_s": 61}, ["met", "missed"]),
        ({"name": "train/thin/ssd_mamba2/4seeds", "batch": 2048, "figure": 9e4, "compile_s": 5, "compile_cached": True},
         ["missed", "n/a (compile was a cache hit)"]),
        ({"name": "latency/ssd_mamba2", "batch": 1, "figure": 2.0}, ["missed"]),  # GPU bound: 1 ms
        # The throughput target names an H100: another card's figure gives no verdict, its compile still does.
        ({"name": "train/thin/ssd_mamba2", "batch": 4096, "figure": 1.05e5, "compile_s": 51, "device": "NVIDIA H200"},
         ["n/a (measured on NVIDIA H200)", "met"]),
        ({"name": "latency/ssd_mamba2", "batch": 1, "figure": 2.0, "device": "CPU (x86_64, 1 device)"}, ["met"]),
    ]
    for rec, statuses in cases:
        got = [status for _, status in perf._target_rows(base | rec)]
        assert got == statuses, (rec, got)


def test_report_names_the_overrides_a_measurement_ran_with(tmp_path):
    rec = {"name": "train/thin/ssd_mamba2", "batch": 8192, "figure": 1.5e5, "unit": "env steps/s",
           "device": "NVIDIA H100 80GB HBM3", "date": "2026-12-16", "overrides": ["ppo.num_envs=8192"]}  # fmt: skip
    path = tmp_path / "r.jsonl"
    path.write_text(json.dumps(rec) + "\n" + json.dumps(rec | {"overrides": []}) + "\n")
    rows = [line for line in perf.report([str(path)]).splitlines() if line.startswith("| train/")]
    assert rows[0].startswith("| train/thin/ssd_mamba2 (ppo.num_envs=8192) | 8192 | 150,000.0") and "| met |" in rows[0]
    assert rows[1].startswith("| train/thin/ssd_mamba2 | 8192 |")


def test_report_tells_apart_measurements_of_other_code(tmp_path):
    rec = {"name": "train/thin/ssd_mamba2", "batch": 2048, "figure": 9.6e4, "unit": "env steps/s",
           "device": "NVIDIA H200", "date": "2026-12-19"}  # fmt: skip
    path = tmp_path / "r.jsonl"
    path.write_text(json.dumps(rec | {"code": "297a7ba"}) + "\n" + json.dumps(rec) + "\n")
    rows = [line for line in perf.report([str(path)]).splitlines() if line.startswith("| train/")]
    assert rows[0].startswith("| train/thin/ssd_mamba2 [code 297a7ba] | 2048 | 96,000.0")
    assert rows[-1].startswith("| train/thin/ssd_mamba2 | 2048 |")
