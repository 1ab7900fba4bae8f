"""Run under XLA_FLAGS=--xla_force_host_platform_device_count=2 (see test_multidevice.py).

One PPO iteration on 1 device and on 2 devices (environments and minibatches sharded, gradients
averaged) from the same state must give the same parameters, up to float tolerance. Full-batch SGD
(one minibatch, one epoch) makes the update independent of how minibatches are shuffled. Adam's
first step is lr * sign(g), which turns float noise in near-zero gradients into +-lr; a large eps
makes the step proportional to the gradient (lr * g / (|g| + eps) ~ g), so the comparison is well
conditioned.
"""

import sys

import jax
import numpy as np

from mjx_quad.config import PRESETS, RunConfig, apply_overrides, with_scene
from mjx_quad.envs import make_env
from mjx_quad.models.policies import make_policy
from mjx_quad.ppo.train_step import make_train_chunk

assert jax.device_count() == 2, jax.devices()
cfg = apply_overrides(PRESETS["smoke"](with_scene(RunConfig(), "flat")), [
    "model.backbone=proprio_only", "env.depth.enabled=False", "ppo.num_envs=8", "ppo.unroll_length=4",
    "ppo.minibatch_size=32", "ppo.num_epochs=1", "train.num_seeds=2",
    "ppo.adam_eps=1.0", "ppo.policy_learning_rate=1.0", "ppo.value_learning_rate=1.0", "ppo.lr_schedule=constant",
])
env = make_env("flat", cfg.env)
ac = make_policy(cfg.model, 93, env.observation_shapes["depth"], 12)
keys = jax.random.split(jax.random.PRNGKey(0), cfg.train.num_seeds)
init1, chunk1 = make_train_chunk(env, ac, cfg, devices=jax.devices()[:1])
init2, chunk2 = make_train_chunk(env, ac, cfg, devices=jax.devices())
s1 = init1(keys)
s2 = init2(keys)
for a, b in zip(jax.tree.leaves(s1), jax.tree.leaves(s2)):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
assert len(s2.env_state.data.qpos.sharding.device_set) == 2  # environments really are split
s1, m1 = chunk1(s1)
s2, m2 = chunk2(s2)
worst = 0.0
for a, b in zip(jax.tree.leaves(s1.params), jax.tree.leaves(s2.params)):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=2e-4, atol=2e-5)
    worst = max(worst, float(np.abs(np.asarray(a) - np.asarray(b)).max()))
for k in ("reward_per_step", "loss/value_loss", "episodes"):
    np.testing.assert_allclose(np.asarray(m1[k]), np.asarray(m2[k]), rtol=1e-4, atol=1e-5)
np.testing.assert_allclose(np.asarray(s1.normalizer.mean), np.asarray(s2.normalizer.mean), rtol=1e-5, atol=1e-6)
changed = max(float(np.abs(np.asarray(a) - np.asarray(b)).max())
              for a, b in zip(jax.tree.leaves(s1.params), jax.tree.leaves(init1(keys).params)))
assert changed > 1e-6, "the iteration did not update the parameters"
print(f"OK: 1 vs 2 devices, max |param diff| {worst:.2e}, update size {changed:.2e}")
sys.exit(0)
