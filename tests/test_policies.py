"""make_policy: shapes, modality use, parameter counts against the paper, jit + grad."""

import dataclasses
import functools
import math
import re

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad.models import BACKBONES, ModelConfig, make_policy
from mjx_quad.models.encoders import ValidConv, cnn_token_grid

SMOKE_CNN = ((16, 4, 2), (32, 3, 2))  # 16 -> 7 -> 3: 9 tokens
SIZES = {
    "paper": (93, (4, 64, 64), 12, ModelConfig()),
    "smoke": (10, (4, 16, 16), 3, ModelConfig(cnn_layers=SMOKE_CNN)),
}
# The paper's Table "Model complexity" (actor parameters). They are reproduced exactly by the
# reference code's sizes, not the paper's text: token width 64, 84-D proprio, 6-D action (paired
# legs), and Mamba2 d_state 16, expand 2, 8 heads of 16 (the only head/state split that fits).
PAPER_PARAMS = {
    "ssd_mamba2": 342_940,
    "transformer": 386_476,
    "transformer_vision": 266_092,
    "mamba2_vision": 222_556,
    "proprio_only": 220_684,
}


def count(tree) -> int:
    return sum(x.size for x in jax.tree.leaves(tree))


@functools.cache
def build(backbone, size):
    """(sizes, ActorCritic, params, evaluate) shared by the tests, because compiling is most of
    their cost on CPU. evaluate(params, obs) -> (mean, log_std, value, grads of a scalar loss)."""
    proprio_size, depth_shape, action_size, base = SIZES[size]
    ac = make_policy(dataclasses.replace(base, backbone=backbone), proprio_size, depth_shape, action_size)
    params = ac.init(jax.random.key(0))

    def loss(params, obs):
        mean, log_std = ac.policy_apply(params, obs)
        value = ac.value_apply(params, obs)
        return jnp.sum(mean**2) + jnp.sum(log_std) + jnp.sum(value**2), (mean, log_std, value)

    @jax.jit
    def evaluate(params, obs):
        if size == "paper":  # gradients at the smoke size only: compiling them dominates on CPU
            return (*loss(params, obs)[1], None)
        (_, outputs), grads = jax.value_and_grad(loss, has_aux=True)(params, obs)
        return (*outputs, grads)

    return (proprio_size, depth_shape, action_size), ac, params, evaluate


def random_obs(key, batch, proprio_size, depth_shape):
    k1, k2 = jax.random.split(key)
    return {
        "proprio": jax.random.normal(k1, (batch, proprio_size)),
        "depth": jax.random.normal(k2, (batch, *depth_shape)),
    }


@pytest.mark.parametrize("size", ["paper", "smoke"])
@pytest.mark.parametrize("backbone", BACKBONES)
def test_shapes_and_modality_dependence(backbone, size):
    (proprio_size, depth_shape, action_size), ac, params, evaluate = build(backbone, size)
    obs = random_obs(jax.random.key(1), 3, proprio_size, depth_shape)
    mean, log_std, value, grads = evaluate(params, obs)
    assert mean.shape == (3, action_size) and log_std.shape == (action_size,) and value.shape == (3,)
    assert all(a.dtype == jnp.float32 for a in (mean, log_std, value))
    np.testing.assert_allclose(log_std, math.log(0.125), rtol=1e-6)
    assert np.abs(mean).max() < 0.1  # small final layer: initial actions near zero
    assert np.all(np.isfinite(value))
    if grads is not None:
        assert all(np.all(np.isfinite(g)) for g in jax.tree.leaves(grads))
        # Every parameter of both networks gets a gradient (unused modalities have none).
        assert all(np.abs(g).max() > 0 for g in jax.tree.leaves(grads)), backbone

    changed_proprio = dict(obs, proprio=obs["proprio"] + 1.0)
    changed_depth = dict(obs, depth=-obs["depth"])
    proprio_effect = np.abs(evaluate(params, changed_proprio)[2] - value).max()
    depth_effect = np.abs(evaluate(params, changed_depth)[2] - value).max()
    expect_proprio = backbone in ("ssd_mamba2", "transformer", "proprio_only")
    expect_depth = backbone != "proprio_only"
    assert (proprio_effect > 1e-6) == expect_proprio, proprio_effect
    assert (depth_effect > 1e-6) == expect_depth, depth_effect
    if not expect_depth:  # a missing unused modality is fine
        assert ac.value_apply(params, {"proprio": obs["proprio"]}).shape == (3,)


@pytest.mark.parametrize("backbone", BACKBONES)
def test_actor_parameter_counts_match_paper_at_reference_code_sizes(backbone):
    config = ModelConfig(backbone=backbone, token_width=64, head_dim=16)
    params = jax.eval_shape(make_policy(config, 84, (4, 64, 64), 6).init, jax.random.key(0))
    assert count(params["policy"]) == PAPER_PARAMS[backbone]
    # The critic is the same network with a 1-unit output layer and no log_std.
    assert count(params["policy"]) - count(params["value"]) == (6 - 1) * (256 + 1) + 6


def test_parameter_counts_at_paper_text_sizes():
    counts = {}
    for backbone in BACKBONES:
        ac = make_policy(ModelConfig(backbone=backbone), 93, (4, 64, 64), 12)
        params = jax.eval_shape(ac.init, jax.random.key(0))
        counts[backbone] = count(params["policy"])
    # Width 128 (the paper's text) roughly doubles every fusion layer, so counts land between the
    # paper's table (width 64) and three times it; the orderings of the paper's table hold.
    for backbone, paper in PAPER_PARAMS.items():
        assert paper <= counts[backbone] < 3 * paper, (backbone, counts[backbone])
    assert counts["proprio_only"] < counts["mamba2_vision"] < counts["transformer_vision"]
    assert counts["transformer_vision"] < counts["ssd_mamba2"] < counts["transformer"]


def test_vmap_over_observations_matches_batch():
    (proprio_size, depth_shape, _), ac, params, evaluate = build("ssd_mamba2", "smoke")
    obs = random_obs(jax.random.key(3), 4, proprio_size, depth_shape)
    per_obs = jax.vmap(
        lambda p, o: ac.value_apply(p, jax.tree.map(lambda x: x[None], o))[0], in_axes=(None, 0)
    )
    single = jax.jit(per_obs)(params, obs)
    np.testing.assert_allclose(single, evaluate(params, obs)[2], atol=1e-5)


def test_intermediates_per_mamba_layer():
    (proprio_size, depth_shape, _), ac, params, _ = build("ssd_mamba2", "smoke")
    obs = random_obs(jax.random.key(4), 2, proprio_size, depth_shape)
    inter = jax.jit(ac.intermediates)(params, obs)
    L, H, d_inner = 1 + 9, 2 * 128 // 32, 2 * 128
    assert sorted(inter) == ["layer_0", "layer_1"]
    for layer in inter.values():
        shapes = {k: v.shape for k, v in layer.items()}
        assert shapes == {"dt": (2, L, H), "B": (2, L, 16), "C": (2, L, 16), "gate": (2, L, d_inner)}
    _, ac, params, _ = build("transformer", "smoke")
    assert jax.jit(ac.intermediates)(params, obs) == {}


@pytest.mark.parametrize("precision, hlo", [("float32", "HIGHEST"), ("tensorfloat32", "HIGH")])
def test_matmul_precision_reaches_every_matmul_and_conv_forward_and_backward(precision, hlo):
    config = ModelConfig(cnn_layers=SMOKE_CNN, matmul_precision=precision)
    ac = make_policy(config, 10, (4, 16, 16), 3)
    params = ac.init(jax.random.key(0))
    obs = random_obs(jax.random.key(1), 2, 10, (4, 16, 16))

    def loss(p):
        return jnp.sum(ac.policy_apply(p, obs)[0]) + jnp.sum(ac.value_apply(p, obs))

    text = jax.jit(jax.grad(loss)).lower(params).as_text()
    precisions = re.findall(r"precision = \[(\w+), \w+\]|precision_config = \[#stablehlo<precision (\w+)>", text)
    seen = {a or b for a, b in precisions}
    assert len(precisions) > 20 and seen == {hlo}  # convs, Dense layers, Mamba2 projections, SSD einsums
    with pytest.raises(ValueError, match="unknown matmul_precision 'fp8'; valid: default, float32, tensorfloat32, bfloat16"):
        ModelConfig(matmul_precision="fp8").validate()


@pytest.mark.parametrize("backbone", BACKBONES)
def test_bfloat16_compute_tracks_float32_with_float32_parameters(backbone):
    # Same parameters, bf16 activations: outputs within bf16's ~3 significant digits of the fp32
    # network (at full fp32 matmul precision, the reference), gradients and parameters fp32, and
    # the big matmuls and convs of the lowered gradient really run in bf16.
    shapes = (10, (4, 16, 16), 3)
    f32 = make_policy(ModelConfig(backbone=backbone, cnn_layers=SMOKE_CNN), *shapes)
    bf16 = make_policy(ModelConfig(backbone=backbone, cnn_layers=SMOKE_CNN, compute_dtype="bfloat16"), *shapes)
    params = f32.init(jax.random.key(0))
    assert jax.tree.map(jnp.shape, bf16.init(jax.random.key(0))) == jax.tree.map(jnp.shape, params)
    obs = random_obs(jax.random.key(1), 8, 10, (4, 16, 16))
    with jax.default_matmul_precision("float32"):
        mean, _ = f32.policy_apply(params, obs)
        value = f32.value_apply(params, obs)
    mean16, log_std16 = bf16.policy_apply(params, obs)
    value16 = bf16.value_apply(params, obs)
    assert mean16.dtype == value16.dtype == log_std16.dtype == jnp.float32
    scale = lambda x: float(jnp.max(jnp.abs(x)))  # noqa: E731
    assert scale(mean16 - mean) < 0.05 * scale(mean) and scale(value16 - value) < 0.05 * scale(value)

    def loss(p):
        return jnp.sum(bf16.policy_apply(p, obs)[0]) + jnp.sum(bf16.value_apply(p, obs))

    grads = jax.jit(jax.grad(loss))(params)
    assert all(g.dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(g))) for g in jax.tree.leaves(grads))
    text = jax.jit(jax.grad(loss)).lower(params).as_text()
    lines = [line for line in text.splitlines() if re.search(r"= stablehlo\.(dot_general|convolution)", line)]
    bf16_ops = [line for line in lines if line.rstrip().endswith("xbf16>")]
    # fp32 stay only the SSD core's batched einsums and the two output layers (out size 3 or 1).
    others = [line for line in lines if line not in bf16_ops]
    assert len(bf16_ops) >= 10
    assert all("batching_dims" in line or re.search(r"tensor<\d+x[13]xf32>", line) for line in others), others
    with pytest.raises(ValueError, match="unknown compute_dtype 'float16'; valid: float32, bfloat16"):
        ModelConfig(compute_dtype="float16").validate()


@pytest.mark.parametrize("image, layer", [((64, 64), (32, 8, 4)), ((15, 15), (64, 4, 2)), ((15, 13), (8, 3, 2)), ((6, 6), (64, 3, 1))])
def test_valid_conv_matches_flax_conv(image, layer):
    # Space-to-depth for kernels that are a multiple of the stride, the plain conv otherwise: both
    # must equal flax's nn.Conv with the same parameters, and a hand sum for one output pixel.
    features, kernel, stride = layer
    x = jax.random.normal(jax.random.PRNGKey(0), (3, *image, 5))
    reference = nn.Conv(features, (kernel, kernel), (stride, stride), padding="VALID")
    params = reference.init(jax.random.PRNGKey(1), x)
    params = jax.tree.map(lambda p: p + 0.1, params)  # a non-zero bias
    ours = ValidConv(features, kernel, stride)
    assert jax.tree.map(jnp.shape, ours.init(jax.random.PRNGKey(1), x)) == jax.tree.map(jnp.shape, params)
    with jax.default_matmul_precision("float32"):
        expected, got = reference.apply(params, x), ours.apply(params, x)
    assert got.shape == expected.shape
    np.testing.assert_allclose(got, expected, atol=1e-4, rtol=1e-4)
    w, b = params["params"]["kernel"], params["params"]["bias"]
    i, j = got.shape[1] - 1, got.shape[2] - 1
    patch = x[1, i * stride : i * stride + kernel, j * stride : j * stride + kernel]
    np.testing.assert_allclose(got[1, i, j], np.einsum("uvc,uvcf->f", patch, w) + b, atol=1e-4, rtol=1e-4)


def test_cnn_token_grids():
    # Nature CNN: (64 - 8) // 4 + 1 = 15, (15 - 4) // 2 + 1 = 6, 6 - 3 + 1 = 4 -> 16 tokens.
    assert cnn_token_grid((64, 64), ModelConfig().cnn_layers) == (4, 4)
    assert cnn_token_grid((16, 16), SMOKE_CNN) == (3, 3)  # 16 -> 7 -> 3
    assert cnn_token_grid((48, 64), ModelConfig().cnn_layers) == (2, 4)  # non-square frames


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(ValueError, match="unknown backbone 'foo'; valid: ssd_mamba2, transformer, "):
        make_policy(ModelConfig(backbone="foo"), 93, (4, 64, 64), 12)
    with pytest.raises(ValueError, match="no visual tokens"):
        make_policy(ModelConfig(), 10, (4, 16, 16), 3)  # the Nature CNN's 8x8 s4 + 4x4 s2 + 3x3 leaves 0
    # proprio_only never builds the CNN, so any depth shape is accepted.
    make_policy(ModelConfig(backbone="proprio_only"), 10, (4, 16, 16), 3)
    with pytest.raises(ValueError, match="temporal=True carries SSM state across control steps for ssd_mamba2 only"):
        make_policy(ModelConfig(backbone="transformer", temporal=True), 93, (4, 64, 64), 12)
    with pytest.raises(ValueError, match="unknown scan_impl"):
        ModelConfig(scan_impl="cuda").validate()
    with pytest.raises(ValueError, match="head_dim 48 must divide"):
        ModelConfig(head_dim=48).validate()
    _, ac, params, _ = build("ssd_mamba2", "smoke")
    with pytest.raises(ValueError, match=r"obs\['depth'\] must be \(batch, 4, 16, 16\)"):
        ac.policy_apply(params, random_obs(jax.random.key(0), 2, 10, (4, 32, 32)))


def test_temporal_sequence_equals_step_by_step_rollout():
    """Temporal ssd_mamba2: one pass over T control steps (training form) equals T single-step calls
    that hand the carry on (rollout form), with the carry reset at an episode start."""
    cfg = ModelConfig(temporal=True, token_width=32, proprio_hidden=(32,), head_hidden=(32,),
                      cnn_layers=((8, 4, 2), (8, 3, 2)), head_dim=16, chunk_size=8)
    ac = make_policy(cfg, 93, (2, 16, 16), 12)
    params = ac.init(jax.random.PRNGKey(0))
    b, t = 3, 5
    rng = np.random.default_rng(1)
    obs = {"proprio": jnp.asarray(rng.normal(size=(b, t, 93)), jnp.float32),
           "depth": jnp.asarray(rng.normal(size=(b, t, 2, 16, 16)), jnp.float32)}
    start = jnp.zeros((b, t), bool).at[:, 0].set(True).at[1, 3].set(True)
    carry = ac.initial_carry(b)
    mean_seq, log_std, carry_seq = ac.policy_sequence(params, obs, carry["policy"], start)
    value_seq, _ = ac.value_sequence(params, obs, carry["value"], start)
    c_pol, c_val, means, values = carry["policy"], carry["value"], [], []
    for i in range(t):
        step = jax.tree.map(lambda x, i=i: x[:, i : i + 1], obs)
        m, _, c_pol = ac.policy_sequence(params, step, c_pol, start[:, i : i + 1])
        v, c_val = ac.value_sequence(params, step, c_val, start[:, i : i + 1])
        means.append(m[:, 0])
        values.append(v[:, 0])
    np.testing.assert_allclose(np.asarray(mean_seq), np.stack(means, 1), atol=2e-5)
    np.testing.assert_allclose(np.asarray(value_seq), np.stack(values, 1), atol=2e-4, rtol=1e-4)
    for x, y in zip(jax.tree.leaves(carry_seq), jax.tree.leaves(c_pol)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), atol=1e-4, rtol=1e-4)
    # The carry matters: the same last observation after different histories gives different actions...
    other = jax.tree.map(lambda x: x.at[:, :2].multiply(-1.0), obs)
    mean_other, _, _ = ac.policy_sequence(params, other, carry["policy"], start)
    assert np.abs(np.asarray(mean_other[0, -1] - mean_seq[0, -1])).max() > 1e-7
    # ... unless an episode start cut the history off (env 1 restarted at step 3).
    np.testing.assert_allclose(np.asarray(mean_other[1, -1]), np.asarray(mean_seq[1, -1]), atol=2e-5)


def outputs_and_grads(ac, params, obs):
    """(mean, log_std, value) of `ac.policy_value_apply` and the gradients of a scalar of them."""

    def loss(p):
        mean, log_std, value = ac.policy_value_apply(p, obs)
        return jnp.sum(jnp.sin(mean)) + jnp.sum(log_std) + jnp.sum(value**2), (mean, log_std, value)

    (_, outputs), grads = jax.jit(jax.value_and_grad(loss, has_aux=True))(params)
    return outputs, grads


# Mamba2 fusion, attention fusion, and no fusion at all (the vision-only variants differ only in
# dropping the proprio token); three, not five, to keep the CPU test time down.
@pytest.mark.parametrize("backbone", ["ssd_mamba2", "transformer", "proprio_only"])
def test_fused_actor_critic_is_the_two_networks(backbone):
    # One vmapped trunk over stacked parameters must give the policy and value networks' own
    # outputs and gradients, on the same parameters, at full fp32 matmul precision.
    shapes = (10, (4, 16, 16), 3)
    base = ModelConfig(backbone=backbone, cnn_layers=SMOKE_CNN, matmul_precision="float32")
    apart = make_policy(dataclasses.replace(base, fused_actor_critic=False), *shapes)
    fused = make_policy(dataclasses.replace(base, fused_actor_critic=True), *shapes)
    params = apart.init(jax.random.key(0))
    obs = random_obs(jax.random.key(1), 8, 10, (4, 16, 16))
    reference, grads_ref = outputs_and_grads(apart, params, obs)
    outputs, grads = outputs_and_grads(fused, params, obs)
    # Apart is the two networks called on their own (the reference path of evaluation).
    np.testing.assert_allclose(reference[0], apart.policy_apply(params, obs)[0], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(reference[2], apart.value_apply(params, obs), rtol=1e-6, atol=1e-7)
    for got, want in zip(outputs, reference):
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6)
    assert jax.tree.structure(grads) == jax.tree.structure(params)
    for (path, got), want in zip(jax.tree_util.tree_leaves_with_path(grads), jax.tree.leaves(grads_ref)):
        np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-6, err_msg=jax.tree_util.keystr(path))


@pytest.mark.parametrize("backbone", ["ssd_mamba2", "proprio_only"])
def test_shared_trunk_is_two_networks_with_tied_trunks(backbone):
    # Reference: the two separate networks with the value network's trunk set to a copy of the
    # policy's. The shared model must give their outputs, and, by the chain rule for tied weights,
    # trunk gradients equal to the sum of both networks' trunk gradients.
    shapes = (10, (4, 16, 16), 3)
    base = ModelConfig(backbone=backbone, cnn_layers=SMOKE_CNN, matmul_precision="float32")
    apart = make_policy(base, *shapes)
    shared = make_policy(dataclasses.replace(base, shared_trunk=True), *shapes)
    params = shared.init(jax.random.key(0))
    assert set(params["value"]["network"]) == {"head"}  # the value network is its head alone
    trunk = {k: v for k, v in params["policy"]["network"].items() if k != "head"}
    tied = {"policy": params["policy"], "value": {"network": {**trunk, "head": params["value"]["network"]["head"]}}}
    assert jax.tree.structure(tied) == jax.tree.structure(apart.init(jax.random.key(0)))
    obs = random_obs(jax.random.key(1), 8, 10, (4, 16, 16))
    want, grads_tied = outputs_and_grads(apart, tied, obs)
    got, grads = outputs_and_grads(shared, params, obs)
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(shared.value_apply(params, obs), want[2], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(shared.policy_apply(params, obs)[0], want[0], rtol=1e-5, atol=1e-6)
    summed = jax.tree.map(lambda a, b: a + b, grads_tied["policy"]["network"], grads_tied["value"]["network"])
    for name in trunk:
        for (path, g), w in zip(jax.tree_util.tree_leaves_with_path(grads["policy"]["network"][name]),
                                jax.tree.leaves(summed[name])):  # fmt: skip
            np.testing.assert_allclose(g, w, rtol=1e-3, atol=1e-6, err_msg=name + jax.tree_util.keystr(path))
    for (path, g), w in zip(jax.tree_util.tree_leaves_with_path(grads["value"]),
                            jax.tree.leaves(grads_tied["value"]["network"]["head"])):  # fmt: skip
        np.testing.assert_allclose(g, w, rtol=1e-3, atol=1e-6, err_msg=jax.tree_util.keystr(path))


def test_shared_trunk_refuses_fused_and_temporal():
    for other in ("fused_actor_critic", "temporal"):
        with pytest.raises(ValueError, match=f"shared_trunk=True.*{other}=True|{other}=True.*shared_trunk"):
            ModelConfig(shared_trunk=True, **{other: True}).validate()
