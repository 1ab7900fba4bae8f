"""XLA settings the command-line tools apply before JAX first touches a device.

XLA reads XLA_FLAGS when its backend starts, so setting the variable in a CLI's `main` (before any
computation) takes effect even though `jax` is already imported.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

# XLA:GPU's fusion autotuner compiles each large fusion twice (native and Triton) and times both. On
# the depth caster's and the salt noise's big broadcast-reduce fusions its Triton attempt never
# finished: measured on an H100 (2026-12-14, experiments/results/bench/*session3_probes.log),
# `vmap(env.step)` with depth at 4096 envs did not compile within 140 s with it, and compiled in
# 23 s without it; run times were unchanged (16.5 vs 18.4 ms with autotuning off altogether).
DEFAULT_FLAGS = ("--xla_gpu_experimental_enable_fusion_autotuner=false",)


def apply_default_xla_flags(environ: MutableMapping[str, str] = os.environ) -> str:
    """Appends every flag of DEFAULT_FLAGS whose name XLA_FLAGS does not already set (so a user's
    own setting wins); returns the resulting XLA_FLAGS."""
    current = environ.get("XLA_FLAGS", "")
    names = {flag.split("=", 1)[0] for flag in current.split()}
    extra = [flag for flag in DEFAULT_FLAGS if flag.split("=", 1)[0] not in names]
    if extra:
        environ["XLA_FLAGS"] = " ".join([current, *extra]).strip()
    return environ.get("XLA_FLAGS", "")
