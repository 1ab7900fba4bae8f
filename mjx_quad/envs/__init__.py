"""Batched, randomised MJX quadruped environments with a ray-cast depth camera."""

from mjx_quad.envs.quadruped_env import ENVS, METRIC_NAMES, EnvState, QuadrupedEnv, make_env

__all__ = ["ENVS", "METRIC_NAMES", "EnvState", "QuadrupedEnv", "make_env"]
