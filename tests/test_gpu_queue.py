"""Every training run that experiments/gpu/session16.sh can queue resolves to a valid run config.

A GPU call is scarce (a few per session, when a machine starts at all): an entry whose arguments
`python -m mjx_quad.train` refuses would spend one on the setup and a one-line error, and a seed
whose arguments differ from its setting's seed 0 would train a run that no table may pool. The
script's DRY_RUN mode prints each entry's arguments as a call would pass them, before any setup;
these tests resolve them with train's own parser and config checks (no JAX), and check each seeded
setting against the config of its committed seed-0 run, with experiments/common's pool check."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from mjx_quad import train

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

import common  # noqa: E402  experiments/common: the pool check every seed-pooled table runs

SCRIPT = ROOT / "experiments" / "gpu" / "session16.sh"
RUNS = ROOT / "experiments" / "results" / "thin_training_24m"
# each seeded setting's committed seed-0 run, trained before SETTING_sN entries existed
SEED0_RUN = {"paper": "ssd_mamba2", "transformer": "transformer", "tvision": "transformer_vision",
             "mvision": "mamba2_vision", "proprio": "proprio_only", "frames8": "ssd_mamba2_frames8",
             "frames16": "ssd_mamba2_frames16", "emptystart": "ssd_mamba2_emptystart"}  # fmt: skip


def _dry_run(mode: str, queue: str | None = None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("QUEUE", "BENCH")} | {"DRY_RUN": mode}
    if queue is not None:
        env["QUEUE"] = queue
    return subprocess.run(["bash", str(SCRIPT)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=30)


def _entry_args(queue: str | None = None) -> dict[str, list[str]]:
    """{entry: the train arguments the script passes for it} for the QUEUE given (None: its default)."""
    done = _dry_run("1", queue)
    assert done.returncode == 0, done.stderr
    return {name: args.split() for name, args in (line.split(":", 1) for line in done.stdout.splitlines())}


ALL_ENTRIES = _dry_run("list").stdout.split()
ENTRIES = _entry_args(" ".join(ALL_ENTRIES))
FIXED = next(line.split('"')[1] for line in SCRIPT.read_text().splitlines() if line.startswith('T="')).split()


def resolved(entry: str):
    """The RunConfig a fresh run of `entry` trains: queue() passes --env thin, then $T, then its arguments."""
    args = train.build_parser().parse_intermixed_args(["--env", "thin", "--run-dir", f"runs/g16/{entry}", "--time-limit", "400",
                                                       *FIXED, *ENTRIES[entry]])  # fmt: skip
    return train.resolve_config(args)  # raises ValueError, with train's one line, if refused


def test_the_entry_list_holds_every_seeded_setting_s_seeds_and_the_default_queue():
    assert len(ALL_ENTRIES) == len(set(ALL_ENTRIES)) == 11 + 9 * len(SEED0_RUN)
    assert {f"{s}_s{n}" for s in SEED0_RUN for n in range(1, 10)} <= set(ALL_ENTRIES)
    assert {"seeds_bf16", "nowalls", "transformer", "frames8", "emptystart"} <= set(ALL_ENTRIES)
    default = _entry_args()
    assert default and set(default) <= set(ENTRIES), default


@pytest.mark.parametrize("queue, named", [("paper_s0", "'paper_s0'"), ("paper_s10", "'paper_s10'"),
                                          ("bogus_s3", "'bogus' is not a seeded setting"), ("shared bogus", "'bogus'")])  # fmt: skip
def test_an_unknown_entry_fails_before_any_setup_in_one_line_naming_it(queue, named):
    done = _dry_run("1", queue)
    assert done.returncode == 2 and done.stdout == "", (done.stdout, done.stderr)
    assert done.stderr.count("\n") == 1 and done.stderr.startswith("error: unknown QUEUE entry") and named in done.stderr
    assert "paper, transformer, tvision" in done.stderr  # the seeded settings are listed


@pytest.mark.parametrize("entry", sorted(ENTRIES))
def test_each_queue_entry_resolves_to_a_valid_run_config(entry):
    config = resolved(entry)
    assert config.env.scene_name == "thin"
    assert config.train.iterations_per_call == 12


@pytest.mark.parametrize("setting", sorted(SEED0_RUN))
def test_each_seeded_setting_s_seeds_pool_with_its_committed_seed_0_run(setting):
    seed0 = common.finished_run_config(RUNS, RUNS / SEED0_RUN[setting])
    seeds = {f"{setting}_s{n}": resolved(f"{setting}_s{n}") for n in range(1, 10)}
    assert [c.train.seed for c in seeds.values()] == list(range(1, 10))
    configs = {SEED0_RUN[setting]: seed0, **seeds}
    common.check_one_setting(configs, f"seeds of {setting}")  # fails, naming the field, if any differs
    common.check_distinct_seeds(configs, f"seeds of {setting}")


def test_a_seed_that_differs_from_its_setting_is_refused_by_the_pool_check():
    paper0 = common.finished_run_config(RUNS, RUNS / "ssd_mamba2")
    with pytest.raises(common.UsageError, match="different settings"):
        common.check_one_setting({"ssd_mamba2": paper0, "frames8_s1": resolved("frames8_s1")}, "mixed")


def test_the_named_entries_train_what_their_names_say():
    bf16 = resolved("seeds_bf16")
    assert (bf16.train.seed, bf16.train.num_seeds, bf16.model.shared_trunk) == (1, 2, True)
    for c in (resolved(f"paper_s{n}") for n in (1, 2, 3)):  # the paper setting: two networks, float32, thin with its walls
        assert not c.model.shared_trunk and c.model.compute_dtype == "float32" and c.env.scene.wall_y > 0
    assert [resolved(e).env.depth.frames for e in ("paper_s1", "frames8", "frames16_s2")] == [4, 8, 16]
    assert resolved("emptystart_s1").env.curriculum.start_density == 0.0 < resolved("paper_s1").env.curriculum.start_density
    assert resolved("nowalls").env.scene.wall_y == 0.0
    backbones = {s: resolved(f"{s}_s1").model.backbone for s in ("paper", "transformer", "tvision", "mvision", "proprio")}
    assert backbones == {"paper": "ssd_mamba2", "transformer": "transformer", "tvision": "transformer_vision",
                         "mvision": "mamba2_vision", "proprio": "proprio_only"}  # fmt: skip
