"""Shared, cached environments and compiled functions: MJX compiles slowly on the CPU, so every test
module reuses the same few programs (same config, same batch size)."""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path

os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")

import jax  # noqa: E402
import pytest  # noqa: E402

from mjx_quad.config import PRESETS, RunConfig, apply_overrides, with_scene  # noqa: E402

BATCH = 8
# Tests run episodes longer than the smoke preset's 16 steps (2 s of standing is 100 steps).
TEST_OVERRIDES = ("env.termination.episode_length=200",)


@functools.cache
def smoke_config(scene: str, *overrides: str) -> RunConfig:
    return apply_overrides(PRESETS["smoke"](with_scene(RunConfig(), scene)), list(overrides)).validate()


@functools.cache
def env_and_fns(scene: str, *overrides: str):
    """(env, jitted vmapped reset, jitted vmapped step) for the smoke-sized `scene`."""
    from mjx_quad.envs import make_env

    env = make_env(scene, smoke_config(scene, *TEST_OVERRIDES, *overrides).env)
    return env, jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """A fresh results directory per experiment test module, with experiments/ importable."""
    experiments = str(Path(__file__).resolve().parents[1] / "experiments")
    if experiments not in sys.path:
        sys.path.insert(0, experiments)
    return tmp_path_factory.mktemp("results")
