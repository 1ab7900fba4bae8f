"""Scenes: the MuJoCo models around the robot, and the per-episode layouts that live in the env state.

Two models are built from one `SceneConfig`:

* the physics model (`full=False`), stepped by MJX: robot, ground, walls and a handful of mocap
  *collision proxies* that each control step take the place of the nearest active obstacles. Fifty
  pillars are never all within reach of the robot; colliding it with all of them every substep
  would multiply the physics cost for nothing (facts.md: 40 obstacle pairs cost ~5x).
* the full model (`full=True`), used by `env.to_mujoco`: every obstacle and goal as a mocap body, for
  rendering, the viewer, and cross-checking our physics and depth against MuJoCo itself.

Layouts (obstacle and goal positions, terrain heights, obstacle velocities) are arrays in the env
state, re-sampled at every reset; neither model bakes one in.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from mjx_quad.config import SceneConfig
from mjx_quad.envs import robot, terrain

UNPLACED = 1e6  # x and y of a dart-throwing slot no candidate filled
PARK_Z = -50.0  # inactive obstacles, collected goals and unused proxies wait here, out of reach and sight
GROUND_RGBA = (0.55, 0.52, 0.45, 1.0)


@struct.dataclass
class Layout:
    """One episode's world. Shapes: Nb obstacles (boxes), Ns sphere obstacles, Ng goals."""

    box_center: jax.Array  # (Nb, 3) pillar centres
    box_active: jax.Array  # (Nb,) bool
    box_velocity: jax.Array  # (Nb, 2) xy velocity, m/s (moving scene; zeros otherwise)
    sphere_center: jax.Array  # (Ns, 3)
    sphere_active: jax.Array  # (Ns,) bool
    goal_center: jax.Array  # (Ng, 3)
    goal_active: jax.Array  # (Ng,) bool, False once collected
    heights: jax.Array  # (nrow, ncol) terrain heights, m; (0, 0) on flat ground


def num_boxes(scene: SceneConfig) -> int:
    return scene.num_obstacles if scene.obstacle == "pillar" else 0


def num_spheres(scene: SceneConfig) -> int:
    return scene.num_obstacles if scene.obstacle == "sphere" else 0


# --------------------------------------------------------------------------------------------------
# Models
# --------------------------------------------------------------------------------------------------


def build_model(scene: SceneConfig, *, full: bool) -> mujoco.MjModel:
    """The physics model (`full=False`) or the full model with every obstacle and goal (`full=True`)."""
    spec = mujoco.MjSpec.from_file(str(robot.ROBOT_XML))
    spec.add_material(name="ground", rgba=GROUND_RGBA)
    spec.add_material(name="obstacle", rgba=(0.75, 0.35, 0.2, 1.0))
    spec.add_material(name="wall", rgba=(0.6, 0.6, 0.65, 1.0))
    spec.add_material(name="goal", rgba=(0.2, 0.8, 0.3, 1.0))
    spec.worldbody.add_light(pos=[0, 0, 6], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    world = spec.worldbody

    if scene.terrain == "rugged":
        grid = terrain.terrain_grid(scene)
        spec.add_hfield(
            name="terrain",
            size=[grid.half_size[0], grid.half_size[1], grid.max_height, grid.base],
            nrow=grid.nrow,
            ncol=grid.ncol,
            userdata=[0.0] * (grid.nrow * grid.ncol),
        )
        world.add_geom(
            name="ground", type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="terrain", pos=list(grid.center),
            contype=1, conaffinity=0, condim=3, material="ground",
        )  # fmt: skip
    else:
        world.add_geom(
            name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
            contype=1, conaffinity=0, condim=3, material="ground",
        )  # fmt: skip

    if scene.wall_y > 0:
        (x0, x1), h = scene.wall_x, scene.wall_height
        for side, name in ((1.0, "wall_left"), (-1.0, "wall_right")):
            # A plane's normal is its local z: rotate about x so it faces the corridor (-side * y).
            angle = side * np.pi / 2
            world.add_geom(
                name=name, type=mujoco.mjtGeom.mjGEOM_PLANE, pos=[(x0 + x1) / 2, side * scene.wall_y, h / 2],
                quat=[np.cos(angle / 2), np.sin(angle / 2), 0, 0], size=[(x1 - x0) / 2, h / 2, 0.05],
                contype=4, conaffinity=0, condim=1, material="wall",
            )  # fmt: skip

    def add_mocap(name: str, **geom) -> None:
        body = world.add_body(name=name, mocap=True, pos=[0, 0, PARK_Z])
        body.add_geom(name=name, **geom)

    box = dict(type=mujoco.mjtGeom.mjGEOM_BOX, size=list(scene.pillar_half_size))
    sphere = dict(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[scene.sphere_radius, 0, 0])
    solid = dict(contype=2, conaffinity=0, condim=3, material="obstacle")
    if scene.obstacle != "none":
        shape = box if scene.obstacle == "pillar" else sphere
        if full:
            for i in range(scene.num_obstacles):
                add_mocap(f"obstacle_{i}", **shape, **solid)
        else:
            for i in range(min(scene.collision_proxies, scene.num_obstacles)):
                add_mocap(f"proxy_{i}", **shape, **solid)
    if not full:
        # MJX broadphase: per collision function, only the nearest pairs (by bounding sphere) are
        # solved. The proxies already are the nearest obstacles; this caps them to what can touch.
        spec.add_numeric(name="max_geom_pairs", data=[scene.max_obstacle_pairs])
    if full:
        for i in range(scene.num_goals):
            add_mocap(
                f"goal_{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[scene.goal_radius, 0, 0],
                contype=0, conaffinity=0, material="goal",
            )  # fmt: skip
    return spec.compile()


def geom_ids(model: mujoco.MjModel, prefix: str) -> np.ndarray:
    """Ids of geoms whose name starts with `prefix`, in name order (proxy_0, proxy_1, ...)."""
    ids = [i for i in range(model.ngeom) if (model.geom(i).name or "").startswith(prefix)]
    return np.asarray(sorted(ids, key=lambda i: int(model.geom(i).name.rsplit("_", 1)[-1])), np.int32)


def mocap_ids(model: mujoco.MjModel, prefix: str) -> np.ndarray:
    """Mocap indices of bodies whose name starts with `prefix`, in name order."""
    bodies = [b for b in range(model.nbody) if (model.body(b).name or "").startswith(prefix)]
    bodies.sort(key=lambda b: int(model.body(b).name.rsplit("_", 1)[-1]))
    return np.asarray([model.body_mocapid[b] for b in bodies], np.int32)


def static_planes(model: mujoco.MjModel, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Np, 3) positions, (Np, 3, 3) rotation matrices and (Np, 2) rendered half-sizes of world planes."""
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names]
    ids = [i for i in ids if i >= 0]
    mats = np.zeros((len(ids), 9))
    for row, i in enumerate(ids):
        mujoco.mju_quat2Mat(mats[row], model.geom_quat[i])
    return (
        model.geom_pos[ids].astype(np.float32).reshape(-1, 3),
        mats.reshape(-1, 3, 3).astype(np.float32),
        model.geom_size[ids, :2].astype(np.float32).reshape(-1, 2),
    )


# --------------------------------------------------------------------------------------------------
# Layout sampling (pure JAX, one environment; vmap adds the batch)
# --------------------------------------------------------------------------------------------------


def poisson_disc(
    rng: jax.Array, n: int, lo: tuple[float, float], hi: tuple[float, float], min_spacing: float, tries: int
) -> tuple[jax.Array, jax.Array]:
    """Dart throwing: up to n points (n, 2) at least `min_spacing` apart, and which were placed (n,).

    Candidates (tries, 2) are uniform and accepted in order, so the placed points come in random
    order and any prefix of them is itself a random Poisson-disc subset (the curriculum activates a
    prefix). Unplaced slots hold (UNPLACED, UNPLACED).

    Every environment step draws a reset world for every environment, so this runs each step. Two
    exact forms give the same layouts: one candidate at a time (`dart_throwing_sequential`, on the
    CPU) and in parallel rounds (`dart_throwing_rounds`, elsewhere), because on a GPU the
    sequential pass is a chain of `tries` (160) steps of tiny kernels, while on the CPU the rounds'
    (tries, tries) work made a 16-env step 35 % slower.
    """
    candidates = jax.random.uniform(rng, (tries, 2), minval=jnp.asarray(lo), maxval=jnp.asarray(hi))
    sequential = functools.partial(dart_throwing_sequential, n=n, min_spacing=min_spacing)
    rounds = functools.partial(dart_throwing_rounds, n=n, min_spacing=min_spacing)
    return jax.lax.platform_dependent(candidates, cpu=sequential, default=rounds)


def dart_throwing_sequential(candidates: jax.Array, n: int, min_spacing: float) -> tuple[jax.Array, jax.Array]:
    """candidates (T, 2) -> (points (n, 2), placed (n,)): a `lax.scan` over the candidates."""

    def throw(carry, c):
        points, count = carry
        ok = (jnp.min(jnp.sum((points - c) ** 2, axis=-1)) >= min_spacing**2) & (count < n)
        slot = jnp.minimum(count, n - 1)
        points = points.at[slot].set(jnp.where(ok, c, points[slot]))
        return (points, count + ok), None

    far = jnp.full((n, 2), UNPLACED, jnp.float32)  # typed: a weak-typed carry would make the layout weak
    (points, count), _ = jax.lax.scan(throw, (far, jnp.int32(0)), candidates)
    return points, jnp.arange(n) < count


def dart_throwing_rounds(candidates: jax.Array, n: int, min_spacing: float) -> tuple[jax.Array, jax.Array]:
    """The same choice as `dart_throwing_sequential`, decided in parallel rounds: a candidate is
    accepted once every earlier candidate too close to it is rejected, and rejected once one of
    them is accepted. Each round decides at least the first undecided candidate, so the rounds end
    at exactly the sequential pass's choice: ~5 rounds (at most ~10 over 2,048 layouts of the
    default scene) instead of 160 steps."""
    tries = candidates.shape[0]
    too_close = jnp.sum((candidates[:, None] - candidates[None]) ** 2, axis=-1) < min_spacing**2
    earlier = too_close & jnp.triu(jnp.ones((tries, tries), bool), k=1)  # [j, i]: j < i and too close

    def decide(state):
        accepted, rejected = state
        undecided = ~(accepted | rejected)
        clear = jnp.all(~earlier | rejected[:, None], axis=0)  # every earlier neighbour rejected
        blocked = jnp.any(earlier & accepted[:, None], axis=0)  # an earlier neighbour accepted
        return accepted | (undecided & clear), rejected | (undecided & blocked)

    none = jnp.zeros(tries, bool)
    accepted, _ = jax.lax.while_loop(lambda s: ~jnp.all(s[0] | s[1]), decide, (none, none))
    first = jnp.nonzero(accepted, size=n, fill_value=tries)[0]  # the first n accepted, in order
    far = jnp.full((1, 2), UNPLACED, jnp.float32)
    return jnp.concatenate([candidates, far])[first], first < tries


def sample_layout(
    rng: jax.Array, scene: SceneConfig, density: jax.Array, grid: terrain.TerrainGrid | None
) -> Layout:
    """A fresh layout; `density` in [0, 1] is the curriculum's fraction of obstacles that are active."""
    k_obst, k_goal, k_terrain, k_vel = jax.random.split(rng, 4)
    n_obst = scene.num_obstacles if scene.obstacle != "none" else 0
    if n_obst:
        xy, placed = poisson_disc(
            k_obst, n_obst, (scene.obstacle_x[0], scene.obstacle_y[0]),
            (scene.obstacle_x[1], scene.obstacle_y[1]), scene.min_spacing, scene.poisson_tries,
        )  # fmt: skip
        active = placed & (jnp.arange(n_obst) < jnp.ceil(density * n_obst))
    else:
        xy, active = jnp.zeros((0, 2)), jnp.zeros((0,), bool)

    def lift(z: float) -> jax.Array:
        return jnp.concatenate([xy, jnp.full((xy.shape[0], 1), z)], axis=-1)

    empty3, empty = jnp.zeros((0, 3)), jnp.zeros((0,), bool)
    if scene.obstacle == "pillar":
        box_center, box_active = lift(scene.pillar_half_size[2]), active
        sphere_center, sphere_active = empty3, empty
    else:
        box_center, box_active = empty3, empty
        sphere_center, sphere_active = (lift(scene.sphere_radius), active) if n_obst else (empty3, empty)
    box_velocity = (
        moving_velocities(k_vel, box_center.shape[0], scene) if scene.moving else jnp.zeros((box_center.shape[0], 2))
    )

    ng = scene.num_goals
    goal_xy = jax.random.uniform(
        k_goal, (ng, 2), minval=jnp.array([scene.goal_x[0], scene.goal_y[0]]),
        maxval=jnp.array([scene.goal_x[1], scene.goal_y[1]]),
    )  # fmt: skip
    goal_center = jnp.concatenate([goal_xy, jnp.full((ng, 1), scene.goal_radius)], axis=-1)

    heights = terrain.sample_heights(k_terrain, grid, scene) if grid is not None else jnp.zeros((0, 0))
    return Layout(
        box_center=box_center, box_active=box_active, box_velocity=box_velocity,
        sphere_center=sphere_center, sphere_active=sphere_active,
        goal_center=goal_center, goal_active=jnp.ones((ng,), bool), heights=heights,
    )  # fmt: skip


def moving_velocities(rng: jax.Array, n: int, scene: SceneConfig) -> jax.Array:
    """(n, 2) velocities: a random axis (x or y) and sign at `obstacle_speed`, or static."""
    k_static, k_axis, k_sign = jax.random.split(rng, 3)
    static = jax.random.uniform(k_static, (n,)) < scene.moving_static_fraction
    axis = jax.random.bernoulli(k_axis, 0.5, (n,))
    sign = jnp.where(jax.random.bernoulli(k_sign, 0.5, (n,)), 1.0, -1.0).astype(jnp.float32)
    speed = jnp.where(static, 0.0, scene.obstacle_speed) * sign
    return jnp.stack([jnp.where(axis, 0.0, speed), jnp.where(axis, speed, 0.0)], axis=-1)


def advance_obstacles(layout: Layout, rng: jax.Array, step: jax.Array, dt: float, scene: SceneConfig) -> Layout:
    """Moves pillars by one control step, bouncing off the obstacle area's edges; re-draws directions
    every `moving_redraw_steps` steps (the reference's moving-obstacle task)."""
    redraw = (step > 0) & (step % scene.moving_redraw_steps == 0)
    velocity = jnp.where(redraw, moving_velocities(rng, layout.box_center.shape[0], scene), layout.box_velocity)
    lo = jnp.array([scene.obstacle_x[0], scene.obstacle_y[0]])
    hi = jnp.array([scene.obstacle_x[1], scene.obstacle_y[1]])
    xy = layout.box_center[:, :2] + velocity * dt
    velocity = jnp.where((xy < lo) | (xy > hi), -velocity, velocity)
    xy = jnp.clip(xy, lo, hi)
    return layout.replace(box_center=layout.box_center.at[:, :2].set(xy), box_velocity=velocity)


def nearest_obstacles(layout: Layout, base_xy: jax.Array, scene: SceneConfig, k: int) -> tuple[jax.Array, jax.Array]:
    """Centres (k, 3) of the k active obstacles nearest to the base (parked where fewer exist)."""
    if scene.obstacle == "pillar":
        centers, active = layout.box_center, layout.box_active
        gap = jnp.maximum(jnp.abs(centers[:, :2] - base_xy) - jnp.asarray(scene.pillar_half_size[:2]), 0.0)
        dist = jnp.linalg.norm(gap, axis=-1)
    else:
        centers, active = layout.sphere_center, layout.sphere_active
        dist = jnp.linalg.norm(centers[:, :2] - base_xy, axis=-1) - scene.sphere_radius
    dist = jnp.where(active, dist, jnp.inf)
    neg, idx = jax.lax.top_k(-dist, k)
    park = jnp.array([0.0, 0.0, PARK_Z])
    return jnp.where(jnp.isfinite(neg)[:, None], centers[idx], park), idx
