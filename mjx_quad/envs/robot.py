"""The quadruped: MJCF location, joint order, standing pose, PD law and the proprioceptive layout.

Everything about the robot that the rest of the code relies on lives here, so a different robot is
one new MJCF plus a new `RobotConfig`.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mjx_quad.config import RobotConfig

ASSETS_DIR = Path(__file__).resolve().parents[2] / "assets"
ROBOT_XML = ASSETS_DIR / "quadruped.xml"

LEGS = ("FR", "FL", "RR", "RL")
JOINT_NAMES = tuple(f"{leg}_{j}" for leg in LEGS for j in ("abduction", "hip", "knee"))
FOOT_GEOMS = tuple(f"{leg}_foot" for leg in LEGS)
# Robot geoms whose contact with an obstacle counts as a collision (the feet do not).
BODY_GEOMS = ("trunk",) + tuple(f"{leg}_{part}" for leg in LEGS for part in ("thigh", "calf"))
NUM_JOINTS = len(JOINT_NAMES)


def default_joint_targets(config: RobotConfig) -> np.ndarray:
    """(12,) standing pose in JOINT_NAMES order."""
    return np.tile(np.asarray(config.standing_pose, np.float32), len(LEGS))


def action_to_targets(action: jax.Array, config: RobotConfig) -> jax.Array:
    """(12,) action in [-1, 1] -> (12,) joint position targets, rad."""
    scale = jnp.tile(jnp.asarray(config.action_scale, jnp.float32), len(LEGS))
    return jnp.asarray(default_joint_targets(config)) + scale * jnp.clip(action, -1.0, 1.0)


def pd_torque(
    q: jax.Array,
    qd: jax.Array,
    q_target: jax.Array,
    kp: jax.Array,
    kd: jax.Array,
    strength: jax.Array,
    motor_friction: jax.Array,
    torque_limit: float,
) -> jax.Array:
    """Motor torque (12,) = strength * clip(KP (q* - q) - KD qd) - motor_friction * qd.

    The clip is the real motor's torque limit; strength and motor friction are the domain-randomised
    actuator imperfections, applied after the limit as on a real, weaker or stickier motor.
    """
    tau = jnp.clip(kp * (q_target - q) - kd * qd, -torque_limit, torque_limit)
    return strength * tau - motor_friction * qd


# --- proprioception -------------------------------------------------------------------------------
# The 93-D proprio vector is four blocks, each `history` steps deep, newest first in each block
# (the reference code's IMU | LastAction | MotorAngle order, plus the paper's base displacement):
PROPRIO_BLOCKS = (
    ("imu", 4),  # roll, pitch (rad), roll rate, pitch rate (rad/s, body frame)
    ("last_action", NUM_JOINTS),  # the joint targets q* sent at the previous steps (rad)
    ("joint_angles", NUM_JOINTS),  # measured joint angles (rad)
    ("base_displacement", 3),  # base displacement over one control step, heading frame (m)
)
PROPRIO_HISTORY = 3


def proprio_layout(history: int = PROPRIO_HISTORY) -> dict[str, slice]:
    """Slices of each block in the flat proprio vector: {'imu': slice(0, 12), ...}."""
    layout, start = {}, 0
    for name, width in PROPRIO_BLOCKS:
        layout[name] = slice(start, start + width * history)
        start += width * history
    return layout


PROPRIO_SIZE = sum(width for _, width in PROPRIO_BLOCKS) * PROPRIO_HISTORY  # 93
assert PROPRIO_SIZE == 93


def roll_pitch_yaw(quat: jax.Array) -> jax.Array:
    """(4,) MuJoCo quaternion (w, x, y, z) -> (3,) roll, pitch, yaw (ZYX intrinsic), rad."""
    w, x, y, z = quat[0], quat[1], quat[2], quat[3]
    roll = jnp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = jnp.arcsin(jnp.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return jnp.stack([roll, pitch, yaw])


def yaw_quat(yaw: jax.Array) -> jax.Array:
    """(4,) quaternion of a rotation by yaw about world z."""
    return jnp.array([jnp.cos(yaw / 2), 0.0, 0.0, jnp.sin(yaw / 2)])


def heading_frame(vec_world: jax.Array, yaw: jax.Array) -> jax.Array:
    """(3,) world vector expressed in the yaw-only (heading) frame of the base."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    return jnp.array([c * vec_world[0] + s * vec_world[1], -s * vec_world[0] + c * vec_world[1], vec_world[2]])

