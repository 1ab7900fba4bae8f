"""Every training run that experiments/gpu/session16.sh can queue resolves to a valid run config.

A GPU call is scarce (a few per session, when a machine starts at all): an entry whose arguments
`python -m mjx_quad.train` refuses would spend one on the setup and a one-line error. This resolves
each entry's arguments exactly as the script passes them, with train's own parser and config
checks, and no JAX."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from mjx_quad import train

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "gpu" / "session16.sh"


def _shell_variables(text: str) -> dict[str, str]:
    """NAME="..." assignments at the start of a line, with $NAME references inside expanded."""
    found: dict[str, str] = {}
    for name, value in re.findall(r'^([A-Z_]+)="([^"]*)"', text, flags=re.M):
        found[name] = re.sub(r"\$([A-Z_]+)", lambda m: found[m.group(1)], value)
    return found


def _queue_entries(text: str) -> dict[str, list[str]]:
    """{entry: the arguments its `queue NAME ARGS... || break` line passes}, variables expanded."""
    variables = _shell_variables(text)
    entries = {}
    for entry, name, args in re.findall(r"^\s+(\w+)\) queue (\w+) (.*?) \|\| break ;;", text, flags=re.M):
        assert entry == name, f"QUEUE entry {entry!r} trains into runs/g16/{name}"
        entries[entry] = re.sub(r"\$([A-Z_]+)", lambda m: variables[m.group(1)], args).split()
    return entries


TEXT = SCRIPT.read_text()
ENTRIES = _queue_entries(TEXT)


def test_the_script_has_the_entries_its_default_queue_names():
    default = re.search(r"for name in \$\{QUEUE:-([^}]*)\}", TEXT).group(1).split()
    assert default and set(default) <= set(ENTRIES), (default, sorted(ENTRIES))
    assert {"seeds_bf16", "paper_s1", "paper_s2", "nowalls"} <= set(ENTRIES)


def test_the_unknown_entry_error_lists_exactly_the_entries():
    listed = re.search(r"unknown QUEUE entry '\$name'; valid: ([^\"]*)\"", TEXT).group(1).split(", ")
    assert sorted(listed) == sorted([*ENTRIES, "none"])  # the hand-kept list cannot drift from the case labels


@pytest.mark.parametrize("entry", sorted(ENTRIES))
def test_each_queue_entry_resolves_to_a_valid_run_config(entry):
    # queue() starts a fresh run as: train --env thin --run-dir DIR --time-limit LIMIT $T ARGS...
    fixed = _shell_variables(TEXT)["T"].split()
    args = train.build_parser().parse_intermixed_args(["--env", "thin", "--run-dir", f"runs/g16/{entry}", "--time-limit", "400",
                                            *fixed, *ENTRIES[entry]])  # fmt: skip
    config = train.resolve_config(args)  # raises ValueError, with train's one line, if refused
    assert config.env.scene_name == "thin"
    assert config.train.iterations_per_call == 12


def test_the_seed_entries_continue_after_seed_0_each_seed_once():
    def resolved(entry):
        return train.resolve_config(train.build_parser().parse_intermixed_args(["--env", "thin", *ENTRIES[entry]]))

    bf16 = resolved("seeds_bf16")
    assert (bf16.train.seed, bf16.train.num_seeds, bf16.model.shared_trunk) == (1, 2, True)
    paper = [resolved(e) for e in ("paper_s1", "paper_s2")]
    assert [(c.train.seed, c.train.num_seeds) for c in paper] == [(1, 1), (2, 1)]
    for c in paper:  # the seed-0 paper setting: two networks, float32, thin with its walls
        assert not c.model.shared_trunk and c.model.compute_dtype == "float32" and c.env.scene.wall_y > 0
    assert [resolved(e).env.depth.frames for e in ("paper_s1", "frames8", "frames16")] == [4, 8, 16]
    frames8_seeds = [resolved(e) for e in ("frames8", "frames8_s1", "frames8_s2")]  # one setting, seeds 0-2
    assert [(c.train.seed, c.env.depth.frames) for c in frames8_seeds] == [(0, 8), (1, 8), (2, 8)]
    assert resolved("emptystart").env.curriculum.start_density == 0.0 < resolved("paper_s1").env.curriculum.start_density
    transformer_seeds = [resolved(e) for e in ("transformer", "transformer_s1", "transformer_s2")]  # seeds 0-2
    assert [(c.train.seed, c.model.backbone, c.model.fused_actor_critic) for c in transformer_seeds] == [
        (0, "transformer", True), (1, "transformer", True), (2, "transformer", True)]  # fmt: skip
    empty_seeds = [resolved(e) for e in ("emptystart", "emptystart_s1")]
    assert [(c.train.seed, c.env.curriculum.start_density) for c in empty_seeds] == [(0, 0.0), (1, 0.0)]
