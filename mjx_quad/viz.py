"""`python -m mjx_quad.viz depth --env rugged --out depth.png`: what the robot sees.

Writes one PNG: MuJoCo's RGB render from the depth camera and from behind the robot, next to our
ray-cast depth (metres) and the normalised, noisy 4-frame observation stack, for a freshly reset
environment (after a few steps of standing so the frame stack fills).
"""

from __future__ import annotations

import argparse
import os
import sys

from mjx_quad.cli import output_file_problem
from mjx_quad.config import SCENES, RunConfig, apply_overrides, with_scene


def depth_figure(scene: str, out: str, seed: int = 0, steps: int = 4, overrides: tuple[str, ...] = ()) -> str:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import jax
    import jax.numpy as jnp
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import mujoco
    import numpy as np

    from mjx_quad.envs import make_env

    cfg = apply_overrides(with_scene(RunConfig(), scene), ["env.randomization.enabled=False", *overrides])
    env = make_env(scene, cfg.env)
    state = jax.jit(env.reset)(jax.random.PRNGKey(seed))
    step = jax.jit(env.step)
    for _ in range(steps):
        state = step(state, jnp.zeros(env.action_size))
    metres = np.asarray(jax.jit(env.render_depth)(state))
    stack = np.asarray(state.obs["depth"])

    m, d = env.to_mujoco(state)
    d_cfg = cfg.env.depth
    renderer = mujoco.Renderer(m, 240, 240)
    renderer.update_scene(d, camera="depth")
    ego = renderer.render().copy()
    cam = mujoco.MjvCamera()
    cam.type, cam.distance, cam.azimuth, cam.elevation = mujoco.mjtCamera.mjCAMERA_FREE, 2.5, 0.0, -25.0
    cam.lookat[:] = d.qpos[:3] + np.array([0.8, 0.0, 0.0])
    renderer.update_scene(d, camera=cam)
    third = renderer.render().copy()
    renderer.close()

    frames = stack.shape[0]
    fig, axes = plt.subplots(1, 3 + frames, figsize=(3.0 * (3 + frames), 3.2))
    axes[0].imshow(third)
    axes[0].set_title(f"{scene}: MuJoCo, behind")
    axes[1].imshow(ego)
    axes[1].set_title("MuJoCo RGB, camera 'depth'")
    im = axes[2].imshow(metres, cmap="viridis", vmin=d_cfg.near, vmax=d_cfg.far)
    axes[2].set_title(f"ray-cast depth (m), {d_cfg.height}x{d_cfg.width}")
    fig.colorbar(im, ax=axes[2], fraction=0.046)
    for i in range(frames):
        axes[3 + i].imshow(stack[i], cmap="gray")
        axes[3 + i].set_title(f"obs frame t-{i} (normalised)")
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m mjx_quad.viz", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("what", choices=["depth"])
    p.add_argument("--env", default="rugged", help=f"scene: {', '.join(SCENES)}")
    p.add_argument("--out", default="depth.png")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("overrides", nargs="*", help="config overrides, e.g. env.depth.height=32")
    args = p.parse_intermixed_args(argv)  # key=value overrides may sit between options
    if args.env not in SCENES:
        p.error(f"unknown env {args.env!r}; valid: {', '.join(SCENES)}")
    if not args.out.endswith(".png"):
        p.error(f"--out {args.out!r} must end in .png")
    if problem := output_file_problem("--out", args.out):
        p.error(problem)
    try:  # a bad override fails now, in one line, not after the scene has compiled
        apply_overrides(with_scene(RunConfig(), args.env), args.overrides).validate()
    except ValueError as err:
        p.error(str(err))
    print(depth_figure(args.env, args.out, args.seed, overrides=tuple(args.overrides)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
