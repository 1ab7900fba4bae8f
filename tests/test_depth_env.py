"""Every scene's depth camera against MuJoCo's own CPU ray casting on `env.to_mujoco(state)`.

The reference is independent of our caster and of our camera maths: the camera pose comes from
MuJoCo's `cam_xpos` / `cam_xmat` of the camera named `depth`, the geometry from the full MuJoCo
model (every obstacle, goal, wall and the terrain), the robot is excluded by geom group.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from conftest import BATCH, env_and_fns

from mjx_quad.envs import depth as depth_lib

# Exact caster settings (no culling shortfall, enough heightfield steps) at a small resolution.
OVERRIDES = ("env.depth.height=24", "env.depth.width=24", "env.depth.max_boxes=24", "env.depth.max_spheres=24",
             "env.depth.hfield_steps=40")  # fmt: skip
ROBOT_GROUP = 5


@functools.cache
def _env(scene):
    env, reset, _ = env_and_fns(scene, *OVERRIDES)
    return env, reset, jax.jit(jax.vmap(env.render_depth))


def _posed(scene, seed):
    """Reset states with the robot yawed, pitched and rolled a little, some deeper in the course."""
    env, reset, _ = _env(scene)
    states = reset(jax.random.split(jax.random.PRNGKey(seed), BATCH))
    rng = np.random.default_rng(seed)
    yaw, pitch, roll = rng.uniform(-0.7, 0.7, BATCH), rng.uniform(-0.12, 0.12, BATCH), rng.uniform(-0.08, 0.08, BATCH)
    cy, sy, cp, sp, cr, sr = (np.cos(yaw / 2), np.sin(yaw / 2), np.cos(pitch / 2), np.sin(pitch / 2),
                              np.cos(roll / 2), np.sin(roll / 2))  # fmt: skip
    quat = np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], -1)  # fmt: skip
    qpos = np.array(states.data.qpos)
    qpos[:, 3:7] = quat
    qpos[:, 0] += rng.uniform(0, 12, BATCH)
    qpos[:, 2] += rng.uniform(-0.03, 0.08, BATCH)
    return env, states.replace(data=states.data.replace(qpos=jnp.asarray(qpos)))


def _reference(env, state) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Planar depth (H, W) from mj_multiRay on the full MuJoCo scene, its hit mask and hit geom ids."""
    m, d = env.to_mujoco(state)
    robot = np.isin(m.geom_bodyid, env._robot_bodies)
    m.geom_group[robot] = ROBOT_GROUP
    mujoco.mj_forward(m, d)
    cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "depth")
    cfg = env.config.depth
    rays = np.asarray(depth_lib.camera_rays(cfg.height, cfg.width, float(m.cam_fovy[cam])), np.float64).reshape(-1, 3)
    vec = rays @ d.cam_xmat[cam].reshape(3, 3).T  # camera-frame z = -1: the distance is planar depth
    n = len(rays)
    dist, geomid = np.zeros(n), np.zeros(n, np.int32)
    groups = np.ones(6, np.uint8)
    groups[ROBOT_GROUP] = 0
    mujoco.mj_multiRay(m, d, d.cam_xpos[cam].copy(), vec.ravel(), groups, 1, -1, geomid, dist, None, n, 1e10)
    hit = (dist >= 0) & (dist < cfg.far)
    depth = np.clip(np.where(dist >= 0, dist, cfg.far), cfg.near, cfg.far)
    shape = (cfg.height, cfg.width)
    return depth.reshape(shape), hit.reshape(shape), np.where(hit, geomid, -1).reshape(shape)


def _edges(geom):
    """Silhouette edges: pixels whose 3x3 neighbourhood sees more than one geom (or geom and sky)."""
    pad = np.pad(geom, 1, mode="edge")
    h, w = geom.shape
    win = np.stack([pad[i:i + h, j:j + w] for i in range(3) for j in range(3)])
    return win.min(0) != win.max(0)


@pytest.mark.parametrize("scene", ["thin", "rugged", "sphere", "moving", "flat"])
def test_render_depth_matches_mj_ray(scene):
    env, states = _posed(scene, seed=7)
    _, _, render = _env(scene)
    ours = np.asarray(render(states), np.float64)
    far = env.config.depth.far
    checked_hits = 0
    for i in range(4):
        state = jax.tree.map(lambda x, i=i: x[i], states)
        ref, hit, geom = _reference(env, state)
        edge = _edges(geom)
        ours_hit = ours[i] < far - 1e-4
        assert not np.any((ours_hit != hit) & ~edge), f"{scene} env {i}: hit/miss differs away from edges"
        both = hit & ours_hit & ~edge
        if both.any():
            assert np.abs(ours[i] - ref)[both].max() < 1e-3, f"{scene} env {i}: depth error >= 1 mm"
        checked_hits += both.sum()
    assert checked_hits > 100  # the comparison saw real geometry


def test_obstacles_and_collected_goals_visibility():
    """Deactivated obstacles and collected goals vanish from the picture (and from MuJoCo's)."""
    env, states = _posed("thin", seed=3)
    _, _, render = _env("thin")
    layout = states.info.layout
    hidden = states.replace(info=states.info.replace(layout=layout.replace(
        box_active=jnp.zeros_like(layout.box_active), goal_active=jnp.zeros_like(layout.goal_active))))  # fmt: skip
    full, empty = np.asarray(render(states)), np.asarray(render(hidden))
    assert np.any(full < empty - 0.1)  # something was visible and is gone
    ref, _, _ = _reference(env, jax.tree.map(lambda x: x[0], hidden))
    assert np.abs(np.asarray(empty[0]) - ref).max() < 1e-3
