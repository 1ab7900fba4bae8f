"""Shared, cached environments and compiled functions: MJX compiles slowly on the CPU, so every test
module reuses the same few programs (same config, same batch size)."""

from __future__ import annotations

import functools
import os
import shutil
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
# One persistent compilation cache for the whole test session: made by the first process (the xdist
# controller, or plain pytest) and inherited by the workers and the CLI subprocesses, so the many
# tests that train or evaluate the same tiny config compile each program once, not once per run.
# Fresh per session (removed at its end), so no test ever sees another session's programs.
_OWN_CACHE = "JAX_COMPILATION_CACHE_DIR" not in os.environ
if _OWN_CACHE:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="mjx_quad_jax_cache_")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")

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


def pytest_sessionfinish(session):
    if _OWN_CACHE and not hasattr(session.config, "workerinput"):  # the process that made it
        shutil.rmtree(os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)

