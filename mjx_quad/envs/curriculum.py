"""Obstacle-density curriculum: sparse to the target density, linearly, as training progresses."""

from __future__ import annotations

import jax.numpy as jnp

from mjx_quad.config import CurriculumConfig


def obstacle_density(cfg: CurriculumConfig, env_steps, total_env_steps: int):
    """Fraction of each scene's obstacles active in episodes starting after `env_steps` (traceable)."""
    if not cfg.enabled:
        return jnp.float32(1.0)
    ramp = max(1.0, cfg.ramp_fraction * total_env_steps)
    progress = jnp.minimum(1.0, jnp.asarray(env_steps, jnp.float32) / ramp)
    return cfg.start_density + (1.0 - cfg.start_density) * progress
