"""Temporal (recurrent) SSD-Mamba2 end to end: PPO trains it on whole unrolls from the stored SSM
state, checkpoints it, and evaluation / load_policy hand the state on across control steps."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad import checkpoint, train
from mjx_quad.evaluate import evaluate

pytestmark = pytest.mark.slow  # trains, evaluates and loads its own program family (~5 min of CPU)


def test_temporal_policy_trains_evaluates_and_loads(tmp_path):
    run = tmp_path / "temporal"
    args = ["--env", "flat", "--preset", "smoke", "--run-dir", str(run), "model.temporal=True", "ppo.minibatch_size=16"]
    assert train.main(args) == 0
    metrics = (run / "metrics.jsonl").read_text().splitlines()
    assert len(metrics) == 4 and '"nonfinite": [0.0]' in metrics[-1]
    result = evaluate(str(run), episodes=2)
    assert np.isfinite(result["summary"]["return"]["mean"])

    policy = checkpoint.load_policy(run)
    assert policy.initial_carry is not None
    d = policy.config.env.depth
    rng = np.random.default_rng(0)
    obs = [{"proprio": jnp.asarray(rng.normal(size=(2, 93)), jnp.float32),
            "depth": jnp.asarray(rng.normal(size=(2, d.frames, d.height, d.width)), jnp.float32)} for _ in range(3)]
    carry = policy.initial_carry(2)
    actions = []
    for t, o in enumerate(obs):
        a, carry = policy.act(o, carry, jnp.full((2,), t == 0))
        actions.append(np.asarray(a))
    assert actions[-1].shape == (2, 12) and np.all(np.abs(actions[-1]) <= 1)
    # Same observation, fresh state vs carried state: the history changes the action.
    fresh, _ = policy.act(obs[-1], policy.initial_carry(2), jnp.ones(2, bool))
    assert np.abs(np.asarray(fresh) - actions[-1]).max() > 0
    # A start flag discards the carried state.
    restarted, _ = policy.act(obs[-1], carry, jnp.ones(2, bool))
    np.testing.assert_allclose(np.asarray(restarted), np.asarray(fresh), atol=1e-6)
    assert jax.tree.structure(carry) == jax.tree.structure(policy.initial_carry(2))
