"""The environment's behaviour, checked by its physical outcome (CPU, 8 envs, one compiled program)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import BATCH, env_and_fns, smoke_config

from mjx_quad.config import RANDOMIZATION_FACTORS, RandomizationConfig, RobotConfig
from mjx_quad.envs import ENVS, make_env, robot
from mjx_quad.envs.randomize import nominal_params, sample_params

SCENE = "thin"


@pytest.fixture(scope="module")
def thin():
    return env_and_fns(SCENE)


def _reset(thin, seed=0):
    env, reset, _ = thin
    return reset(jax.random.split(jax.random.PRNGKey(seed), BATCH))


def _nominal(env, states):
    params = nominal_params(env.config.robot, env._num_bodies)
    params = jax.tree.map(lambda x: jnp.broadcast_to(x, (BATCH,) + jnp.shape(x)), params)
    return states.replace(info=states.info.replace(params=params))


def _set(states, **fields):
    """Replace leaves of info.params / info.layout / data for all envs (values are batched arrays)."""
    info = states.info
    params = info.params.replace(**{k[2:]: v for k, v in fields.items() if k.startswith("p_")})
    layout = info.layout.replace(**{k[2:]: v for k, v in fields.items() if k.startswith("l_")})
    data = states.data.replace(**{k[2:]: v for k, v in fields.items() if k.startswith("d_")})
    return states.replace(info=info.replace(params=params, layout=layout), data=data)


def _run(step, states, action, n):
    traj = []
    for _ in range(n):
        states = step(states, action)
        traj.append(states)
    return states, traj


def test_shapes_dtypes_and_jit_vmap(thin):
    env, _, step = thin
    states = _reset(thin)
    d = env.config.depth
    assert states.obs["proprio"].shape == (BATCH, robot.PROPRIO_SIZE) == (BATCH, 93)
    assert states.obs["depth"].shape == (BATCH, d.frames, d.height, d.width)
    assert env.observation_shapes == {"proprio": (93,), "depth": (d.frames, d.height, d.width)}
    assert env.action_size == 12
    nxt = step(states, jnp.zeros((BATCH, 12)))
    for leaf in jax.tree.leaves((nxt.obs, nxt.reward, nxt.done, nxt.metrics)):
        assert leaf.dtype == jnp.float32 and np.all(np.isfinite(leaf))
    assert nxt.reward.shape == nxt.done.shape == (BATCH,)


@pytest.mark.parametrize("scene", sorted(ENVS))
def test_one_compiled_step_serves_fresh_stepped_and_restored_states(scene):
    # Same leaf types (weak types included) after reset, after a step, and after a round trip through
    # numpy as a checkpoint restore makes: otherwise each kind of state compiles the step again.
    # Traced only (eval_shape), so every scene's layout sampler is covered without a compile.
    env = make_env(scene, smoke_config(scene).env)
    keys = jax.random.split(jax.random.PRNGKey(0), BATCH)
    fresh = jax.eval_shape(jax.vmap(env.reset), keys)
    stepped = jax.eval_shape(jax.vmap(env.step), fresh, jax.ShapeDtypeStruct((BATCH, 12), jnp.float32))
    restored = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), fresh)  # never weak

    def types(tree):
        return [(jax.tree_util.keystr(p), x.shape, x.dtype, x.weak_type) for p, x in jax.tree_util.tree_flatten_with_path(tree)[0]]

    assert types(fresh) == types(stepped) == types(restored)


def test_determinism_for_a_fixed_seed(thin):
    _, _, step = thin
    a, b = _reset(thin, seed=3), _reset(thin, seed=3)
    actions = 0.5 * jax.random.normal(jax.random.PRNGKey(0), (BATCH, 12))
    a, b = step(a, actions), step(b, actions)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_layouts_differ_across_resets_and_auto_resets(thin):
    env, _, step = thin
    s1, s2 = _reset(thin, seed=1), _reset(thin, seed=2)
    assert not np.allclose(s1.info.layout.box_center, s2.info.layout.box_center)
    assert not np.allclose(s1.info.layout.box_center[0], s1.info.layout.box_center[1])  # per environment
    # Poisson disc: active pillars at least min_spacing apart.
    c, act = np.asarray(s1.info.layout.box_center[0, :, :2]), np.asarray(s1.info.layout.box_active[0])
    dist = np.linalg.norm(c[act][:, None] - c[act][None], axis=-1) + np.eye(act.sum()) * 99
    assert dist.min() >= env.scene.min_spacing - 1e-5
    # Force a time limit: the automatic reset draws a new layout, a new robot and restarts counters.
    ep = s1.info.episode.replace(length=jnp.full((BATCH,), env.config.termination.episode_length - 1, jnp.int32))
    s = step(s1.replace(info=s1.info.replace(episode=ep)), jnp.zeros((BATCH, 12)))
    assert np.all(s.done == 1) and np.all(s.truncated == 1)
    assert np.all(s.info.episode.length == 0)
    assert not np.allclose(s.info.layout.box_center, s1.info.layout.box_center)
    assert not np.allclose(s.info.params.kp, s1.info.params.kp)
    np.testing.assert_allclose(s.metrics["length"], env.config.termination.episode_length)


def test_standing_robot_stays_up_for_two_seconds(thin):
    env, _, step = thin
    states = _nominal(env, _reset(thin))
    steps = int(round(2.0 / env.config.robot.ctrl_dt))
    states, traj = _run(step, states, jnp.zeros((BATCH, 12)), steps)
    assert not any(np.any(s.done) for s in traj), "a standing robot fell or was reset"
    heights = np.stack([s.data.qpos[:, 2] for s in traj])
    assert heights.min() > 0.21 and heights[-1].min() > 0.23
    up_z = np.asarray(jax.vmap(lambda q: 1 - 2 * (q[1] ** 2 + q[2] ** 2))(states.data.qpos[:, 3:7]))
    assert up_z.min() > 0.98
    # Nearly still: the base drifts less than 5 cm in 2 s.
    assert np.abs(np.asarray(states.data.qpos[:, :2] - traj[0].data.qpos[:, :2])).max() < 0.05


def test_push_into_pillar_collides_free_space_does_not(thin):
    env, _, step = thin
    states = _nominal(env, _reset(thin))
    base = np.asarray(states.data.qpos[:, :3])
    centers = np.array(states.info.layout.box_center)
    active = np.zeros_like(np.asarray(states.info.layout.box_active))
    # Envs 0-3: one pillar 0.45 m ahead of the trunk centre; envs 4-7: no obstacle anywhere.
    centers[:4, 0, :2] = base[:4, :2] + np.array([0.45, 0.0])
    active[:4, 0] = True
    qvel = np.array(states.data.qvel)
    qvel[:, 0] = 2.0  # a forced push forward
    states = _set(states, l_box_center=jnp.asarray(centers), l_box_active=jnp.asarray(active), d_qvel=jnp.asarray(qvel))
    states, traj = _run(step, states, jnp.zeros((BATCH, 12)), 15)
    collisions = np.asarray(states.info.episode.collisions)
    assert np.all(collisions[:4] >= 1), collisions
    assert np.all(collisions[4:] == 0), collisions
    # The pillar stopped the pushed robots; the free ones travelled further.
    travelled = np.asarray(states.data.qpos[:, 0]) - base[:, 0]
    assert travelled[:4].max() < travelled[4:].min()


def test_sphere_reward_is_collected_exactly_once(thin):
    env, _, step = thin
    states = _nominal(env, _reset(thin))
    base = np.asarray(states.data.qpos[:, :3])
    goals = np.array(states.info.layout.goal_center)
    goals[:, :, :2] = 100.0  # all goals far away ...
    goals[:4, 0, :2] = base[:4, :2]  # ... except one right at the base of envs 0-3
    states = _set(states, l_goal_center=jnp.asarray(goals))
    rewards = []
    for _ in range(5):
        states = step(states, jnp.zeros((BATCH, 12)))
        rewards.append(np.asarray(states.reward))
    rewards = np.stack(rewards)  # (5, BATCH)
    bonus = env.config.reward.sphere
    assert np.all(rewards[0, :4] > bonus - 5) and np.all(rewards[1:, :4] < bonus / 2)
    assert np.all(rewards[:, 4:] < bonus / 2)
    np.testing.assert_array_equal(np.asarray(states.info.episode.spheres), [1, 1, 1, 1, 0, 0, 0, 0])
    assert not np.any(np.asarray(states.info.layout.goal_active[:4, 0]))


def _same_start(states, index=0):
    return jax.tree.map(lambda x: jnp.broadcast_to(x[index], x.shape), states)


def test_each_randomised_parameter_changes_its_dynamics(thin):
    env, _, step = thin
    r = env.config.robot
    start = _same_start(_nominal(env, _reset(thin)))
    p = start.info.params
    nb = env._num_bodies
    # Env i changes one parameter from nominal: 0 nominal, 1 kp, 2 kd, 3 motor strength,
    # 4 motor friction, 5 body mass, 6 link inertia, 7 latency.
    kp = p.kp.at[1].set(90.0)
    kd = p.kd.at[2].set(3.0)
    strength = p.motor_strength.at[3].set(0.8)
    mfric = p.motor_friction.at[4].set(0.05 * 20)
    mass = p.mass_scale.at[5].set(jnp.full((nb,), 1.2))
    inertia = p.inertia_scale.at[6].set(jnp.full((nb,), 1.5))
    lat_sub = p.latency_substeps.at[7].set(int(round(0.04 / r.sim_dt)))
    lat_frames = p.latency_frames.at[7].set(int(round(0.04 / r.ctrl_dt)))
    states = _set(start, p_kp=kp, p_kd=kd, p_motor_strength=strength, p_motor_friction=mfric, p_mass_scale=mass,
                  p_inertia_scale=inertia, p_latency_substeps=lat_sub, p_latency_frames=lat_frames)  # fmt: skip
    action = jnp.tile(jnp.array([0.0, 0.8, -0.8] * 4), (BATCH, 1))  # crouch: big hip/knee targets
    targets = np.asarray(robot.action_to_targets(action[0], r))
    states, traj = _run(step, states, action, 6)
    q = np.stack([np.asarray(s.data.qpos[:, 7:]) for s in traj])  # (T, BATCH, 12)
    err = np.abs(q - targets).mean(axis=-1)  # (T, BATCH) tracking error
    for i in range(1, 7):  # latency (env 7) changes what is observed, not the motion: checked below
        assert np.abs(q[:, i] - q[:, 0]).max() > 1e-3, f"parameter of env {i} did not change the motion"
    assert err[2, 1] < err[2, 0], "higher KP should track the target faster"
    assert err[2, 3] > err[2, 0], "a weaker motor should track worse"
    qd = np.stack([np.asarray(s.data.qvel[:, 6:]) for s in traj])
    assert np.abs(qd[1, 2]).mean() < np.abs(qd[1, 0]).mean(), "more damping should slow the joints"
    assert np.abs(qd[1, 4]).mean() < np.abs(qd[1, 0]).mean(), "motor friction should slow the joints"
    # Latency: env 7 observes joint angles from 40 ms ago, env 0 from now.
    layout = robot.proprio_layout()
    seen = np.asarray(states.obs["proprio"][:, layout["joint_angles"]][:, :12])
    assert np.abs(seen[0] - np.asarray(states.data.qpos[0, 7:])).max() < 1e-5
    assert np.abs(seen[7] - np.asarray(traj[-3].data.qpos[7, 7:])).max() < 1e-5
    # Heavier bodies sag more under the same gains; (the inertia change showed up in q above).
    still = _same_start(_nominal(env, _reset(thin)))
    still = _set(still, p_mass_scale=still.info.params.mass_scale.at[5].set(jnp.full((nb,), 1.2)))
    still, _ = _run(step, still, jnp.zeros((BATCH, 12)), 25)
    z = np.asarray(still.data.qpos[:, 2])
    assert z[5] < z[0] - 1e-3


def test_lateral_friction_changes_sliding(thin):
    env, _, step = thin
    start = _same_start(_nominal(env, _reset(thin)))
    # A steady 30 N sideways pull on the trunk: slippery feet (mu 0.1) slide, grippy ones (1.25) hold.
    # (Inside the randomised range [0.5, 1.25] the difference shows under walking loads; the pull is
    # kept gentle so the robot does not tip over.)
    friction = jnp.array([0.1, 1.25] * 4, jnp.float32)
    settled, _ = _run(step, _set(start, p_friction=friction), jnp.zeros((BATCH, 12)), 25)
    xfrc = settled.data.xfrc_applied.at[:, env._trunk, 1].set(30.0)
    states, _ = _run(step, _set(settled, d_xfrc_applied=xfrc), jnp.zeros((BATCH, 12)), 20)
    slide = np.asarray(states.data.qpos[:, 1] - settled.data.qpos[:, 1])
    assert slide[0] > 1.5 * slide[1] and slide[0] > slide[1] + 0.02, slide


def test_randomisation_samples_within_ranges(thin):
    env, _, _ = thin
    p = _reset(thin).info.params
    dr = env.config.randomization
    for name in ("kp", "kd", "friction"):
        v = np.asarray(getattr(p, name))
        lo, hi = getattr(dr, name)
        assert v.min() >= lo and v.max() <= hi and v.std() > 0
    assert np.asarray(p.mass_scale).min() >= dr.mass_scale[0] and np.asarray(p.mass_scale).max() <= dr.mass_scale[1]
    assert np.asarray(p.latency_substeps).max() <= round(dr.latency[1] / env.config.robot.sim_dt)


def test_randomising_one_factor_keeps_the_rest_of_the_robot_nominal():
    # `evaluate --randomize-only`: the draws outside the named factors must be the nominal robot.
    robot_cfg, num_bodies = RobotConfig(), 13
    keys = jax.random.split(jax.random.PRNGKey(0), 64)
    nominal = nominal_params(robot_cfg, num_bodies)

    def draws(cfg):
        return jax.vmap(lambda k: sample_params(k, cfg, robot_cfg, num_bodies))(keys)

    none = draws(RandomizationConfig().only((), robot_cfg))
    jax.tree.map(lambda x, n: np.testing.assert_allclose(x, np.broadcast_to(n, x.shape), rtol=1e-6), none, nominal)
    latency_only = draws(RandomizationConfig().only(("latency",), robot_cfg))
    for name in ("kp", "kd", "friction", "motor_strength", "motor_friction", "mass_scale", "inertia_scale"):
        got = np.asarray(getattr(latency_only, name))
        np.testing.assert_allclose(got, np.broadcast_to(getattr(nominal, name), got.shape), rtol=1e-6, err_msg=name)
    lag = np.asarray(latency_only.latency_substeps)
    assert lag.min() >= 0 and lag.max() <= round(0.04 / robot_cfg.sim_dt) and lag.std() > 0
    with pytest.raises(ValueError, match=f"^unknown randomisation factor 'lag'; valid: {', '.join(RANDOMIZATION_FACTORS)}$"):
        RandomizationConfig().only(("latency", "lag"), robot_cfg)


def test_make_env_rejects_unknown_names():
    with pytest.raises(ValueError, match="unknown env 'foo'; valid: thin, rugged, sphere, flat, moving"):
        make_env("foo")
