"""Compile-time probe: builds one program, prints `PROBE <name> compile_s=<s> run_ms=<ms>`.

    python experiments/gpu/compile_probe.py {env_depth,env_physics,render,noise,train} [scene] [num_envs]

Run under different XLA_FLAGS to find what makes a program compile slowly on the GPU.
"""

import sys
import time

import jax
import jax.numpy as jnp

from mjx_quad import perf
from mjx_quad.envs import depth as depth_lib
from mjx_quad.envs import make_env


def main(program: str, scene: str = "thin", num_envs: int = 4096) -> None:
    cfg = perf.run_config(scene, [f"env.depth.enabled={program != 'env_physics'}"])
    env = make_env(scene, cfg.env)
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), num_envs))
    action = jnp.zeros((num_envs, env.action_size))
    d = cfg.env.depth
    if program in ("env_depth", "env_physics"):
        fn, args = jax.vmap(env.step), (states, action)
    elif program == "render":
        fn, args = jax.vmap(env.render_depth), (states,)
    elif program == "noise":
        def fn(key, frames):
            keys = jax.random.split(key, frames.shape[0])
            noisy = jax.vmap(lambda k, f: depth_lib.salt_noise(k, f, d.far, d.noise_min_pixels, d.noise_max_pixels))(keys, frames)
            return depth_lib.normalize_depth(noisy)

        args = (jax.random.PRNGKey(0), jnp.full((num_envs, d.height, d.width), 3.0))
    elif program == "train":
        from mjx_quad.models.policies import make_policy
        from mjx_quad.ppo.train_step import make_train_chunk

        ac = make_policy(cfg.model, env.observation_shapes["proprio"][0], env.observation_shapes["depth"], env.action_size)
        init, chunk = make_train_chunk(env, ac, cfg)
        state = init(jax.random.split(jax.random.PRNGKey(0), 1))
        t0 = time.perf_counter()
        compiled = chunk.lower(state).compile()
        c = time.perf_counter() - t0
        state, _ = compiled(state)
        jax.block_until_ready(state)
        t0 = time.perf_counter()
        state, _ = compiled(state)
        jax.block_until_ready(state)
        print(f"PROBE {program} {scene} compile_s={c:.1f} run_ms={1000 * (time.perf_counter() - t0):.1f}", flush=True)
        return
    else:
        raise SystemExit(f"unknown program {program!r}; valid: env_depth, env_physics, render, noise, train")
    timing = perf.time_jitted(fn, *args, repeats=3)
    print(f"PROBE {program} {scene} compile_s={timing.compile_s:.1f} run_ms={1000 * timing.median_s:.2f}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1], *(sys.argv[2:3] or []), *[int(x) for x in sys.argv[3:4]])
