"""`python -m mjx_quad.complexity --quick`, run as a function: structure and agreement with make_policy."""

import dataclasses
import json

import jax
import pytest

from mjx_quad import complexity
from mjx_quad.models import BACKBONES, ModelConfig, make_policy

pytestmark = pytest.mark.slow  # compiles a train step of each of the five backbones (~2.5 min of CPU)


@pytest.fixture(scope="module")
def result():
    return complexity.run(quick=True)


def test_model_rows_match_make_policy(result):
    rows = {row["backbone"]: row for row in result["models"]}
    assert sorted(rows) == sorted(BACKBONES)
    for backbone, row in rows.items():
        ac = make_policy(ModelConfig(backbone=backbone), 93, (4, 64, 64), 12)
        params = (
            ac.init(jax.random.key(0))
            if backbone == "proprio_only"
            else jax.eval_shape(ac.init, jax.random.key(0))
        )
        actor = sum(x.size for x in jax.tree.leaves(params["policy"]))
        critic = sum(x.size for x in jax.tree.leaves(params["value"]))
        assert row["actor_params"] == actor and row["actor_critic_params"] == actor + critic
        assert row["size_mb"] == pytest.approx(actor * 4 / 2**20)
        # The paper's counts are those of the reference code's sizes, which ours reproduce.
        assert row["reference_sizes"]["actor_params"] == row["paper"]["params"]


def test_flops_and_memory_are_plausible(result):
    rows = {row["backbone"]: row for row in result["models"]}
    # The Nature CNN alone is 3.6 M multiply-adds (7.2 MFLOPs) per 4x64x64 observation; the
    # proprio MLP 93 -> 256 -> 256 -> head is about 0.2 M multiply-adds.
    for backbone in BACKBONES:
        assert rows[backbone]["mflops"] > (7.2 if backbone != "proprio_only" else 0.3)
        assert rows[backbone]["mflops"] < 40
        # Each compiled train step at minibatch 1024 holds at least the 1024 observations.
        obs_mb = 1024 * 4 * (93 + (4 * 64 * 64 if backbone != "proprio_only" else 0)) / 2**20
        assert rows[backbone]["train_step_mb"] > obs_mb
    # Vision dominates arithmetic, as in the paper: fused and vision-only within 20% of each other.
    assert rows["proprio_only"]["mflops"] < 0.1 * rows["mamba2_vision"]["mflops"]
    assert rows["ssd_mamba2"]["mflops"] == pytest.approx(rows["transformer"]["mflops"], rel=0.2)
    # At the reference code's sizes our FLOPs land within 10% of the paper's for the vision models.
    for backbone in ("ssd_mamba2", "transformer", "transformer_vision", "mamba2_vision"):
        assert rows[backbone]["reference_sizes"]["mflops"] == pytest.approx(
            rows[backbone]["paper"]["mflops"], rel=0.1
        )


def test_scaling_sweep_structure(result):
    rows = result["scaling"]
    assert {(r["layer"], r["tokens"]) for r in rows} == {
        (layer, tokens)
        for layer in ("mamba2_chunked", "mamba2_scan", "attention")
        for tokens in (17, 65, 257)
    }
    for r in rows:
        assert r["train_ms"] > 0 and r["train_mb"] > 0 and r["width"] == 128
    by = {(r["layer"], r["tokens"]): r["train_mb"] for r in rows}
    # Memory grows with tokens for every layer; the scan's backward keeps every per-token state, so
    # it needs more than the chunked form (the reason training uses chunked).
    for layer in ("mamba2_chunked", "mamba2_scan", "attention"):
        assert by[(layer, 17)] < by[(layer, 65)] < by[(layer, 257)]
    assert by[("mamba2_scan", 257)] > by[("mamba2_chunked", 257)]


def test_report_and_json(result):
    text = complexity.format_report(result)
    for backbone in BACKBONES:
        assert backbone in text
    assert "342,940" in text and "mamba2_chunked" in text
    assert json.loads(json.dumps(result))["models"][0]["backbone"] == BACKBONES[0]


def test_bad_sweep_arguments_raise():
    with pytest.raises(ValueError, match="token counts and batch must be positive"):
        complexity.run(quick=True, token_counts=(0,))
    with pytest.raises(ValueError, match="unknown backbone"):
        complexity.run(quick=True, config=dataclasses.replace(ModelConfig(), backbone="rnn"))


def test_complexity_table_tabulates_a_saved_result(result, results):
    # The experiment script from the JSON `python -m mjx_quad.complexity --json` writes (the same
    # measurement as this module's), and a file that is not one is refused in one line.
    import complexity_table

    saved = results / "complexity.json"
    saved.write_text(json.dumps(result, default=str))
    out = complexity_table.main(["--from-json", str(saved), "--out", str(results / "complexity")])
    text = (out / "models.md").read_text()
    assert "342,940" in text and "ssd_mamba2" in text
    assert "mamba2_chunked" in (out / "scaling.md").read_text()
    (results / "other.json").write_text("{}")
    with pytest.raises(SystemExit):
        complexity_table.main(["--from-json", str(results / "other.json"), "--out", str(results / "bad")])
    assert not (results / "bad").exists()
