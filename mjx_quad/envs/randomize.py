"""Per-episode domain randomisation (the paper's table), sampled at every reset.

The sampled values live in the env state (`PhysicsParams`) and are written into a per-environment
copy of the MJX model inside `step`, so under `vmap` every environment has its own dynamics and a
new draw every episode. (Brax's DomainRandomizationVmapWrapper samples once per training run.)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjx_quad._mjx import mjx
from mjx_quad.config import RandomizationConfig, RobotConfig
from mjx_quad.envs.robot import NUM_JOINTS


@struct.dataclass
class PhysicsParams:
    """One episode's robot. Shapes: scalars unless noted; nb = number of robot bodies."""

    kp: jax.Array
    kd: jax.Array
    motor_strength: jax.Array  # (12,) torque multiplier
    motor_friction: jax.Array  # (12,) N m s / rad
    friction: jax.Array  # lateral friction of feet and ground
    mass_scale: jax.Array  # (nb,)
    inertia_scale: jax.Array  # (nb,)
    latency_substeps: jax.Array  # int: proprio delay in physics substeps
    latency_frames: jax.Array  # int: depth delay in control steps


def nominal_params(robot: RobotConfig, num_bodies: int) -> PhysicsParams:
    v = robot.nominal_factors()
    return PhysicsParams(
        kp=jnp.float32(v["kp"]), kd=jnp.float32(v["kd"]),
        motor_strength=jnp.full(NUM_JOINTS, v["motor_strength"], jnp.float32),
        motor_friction=jnp.full(NUM_JOINTS, v["motor_friction"], jnp.float32),
        friction=jnp.float32(v["friction"]),
        mass_scale=jnp.full(num_bodies, v["mass_scale"], jnp.float32),
        inertia_scale=jnp.full(num_bodies, v["inertia_scale"], jnp.float32),
        latency_substeps=jnp.int32(round(v["latency"] / robot.sim_dt)),
        latency_frames=jnp.int32(round(v["latency"] / robot.ctrl_dt)),
    )  # fmt: skip


def sample_params(rng: jax.Array, cfg: RandomizationConfig, robot: RobotConfig, num_bodies: int) -> PhysicsParams:
    if not cfg.enabled:
        return nominal_params(robot, num_bodies)
    keys = jax.random.split(rng, 8)

    def u(key, bounds, shape=()):
        return jax.random.uniform(key, shape, minval=bounds[0], maxval=bounds[1])

    latency = u(keys[7], cfg.latency)
    return PhysicsParams(
        kp=u(keys[0], cfg.kp), kd=u(keys[1], cfg.kd),
        motor_strength=u(keys[2], cfg.motor_strength, (NUM_JOINTS,)),
        motor_friction=u(keys[3], cfg.motor_friction, (NUM_JOINTS,)),
        friction=u(keys[4], cfg.friction),
        mass_scale=u(keys[5], cfg.mass_scale, (num_bodies,)),
        inertia_scale=u(keys[6], cfg.inertia_scale, (num_bodies,)),
        latency_substeps=jnp.round(latency / robot.sim_dt).astype(jnp.int32),
        latency_frames=jnp.round(latency / robot.ctrl_dt).astype(jnp.int32),
    )  # fmt: skip


def max_latency_substeps(cfg: RandomizationConfig, robot: RobotConfig) -> int:
    return int(np.round(cfg.latency[1] / robot.sim_dt)) if cfg.enabled else 0


def max_latency_frames(cfg: RandomizationConfig, robot: RobotConfig) -> int:
    return int(np.round(cfg.latency[1] / robot.ctrl_dt)) if cfg.enabled else 0


def randomized_model(
    model: mjx.Model, params: PhysicsParams, robot_bodies: np.ndarray, friction_geoms: np.ndarray
) -> mjx.Model:
    """The MJX model with this episode's masses, inertias and friction written in."""
    mass = model.body_mass.at[robot_bodies].multiply(params.mass_scale)
    inertia = model.body_inertia.at[robot_bodies].multiply(params.inertia_scale[:, None])
    friction = model.geom_friction.at[friction_geoms, 0].set(params.friction)
    return model.tree_replace({"body_mass": mass, "body_inertia": inertia, "geom_friction": friction})
