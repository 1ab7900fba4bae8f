"""`python -m mjx_quad.evaluate`: the paper's metrics for a trained policy, on any scene.

    python -m mjx_quad.evaluate --checkpoint runs/thin_ssd_mamba2_s0 --env rugged --episodes 64
    python -m mjx_quad.evaluate --checkpoint runs/thin_ssd_mamba2_s0 --env flat env.scene.wall_y=3.1
    python -m mjx_quad.evaluate --checkpoint runs/thin_ssd_mamba2_s0 --randomize-only latency,friction

The second is a probe: `flat` with `thin`'s side walls added (env.scene.FIELD=VALUE overrides change
the evaluation scene's layout, nothing else). The third draws the sensing latency (proprioception
and depth) and the friction from their training ranges every episode; the rest of the robot stays
nominal.

All episodes run in parallel on the device, one per environment, for a full episode (999 steps) or
until they end. Domain randomisation is off unless --randomize; obstacles are at full density.
Prints mean +/- std of Return, Collision Times (the paper's convention: obstacle scenes only,
over episodes with at least one collision), Distance Moved (m), spheres collected and fall rate.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
import sys

import numpy as np

from mjx_quad.cli import output_file_problem
from mjx_quad.config import RANDOMIZATION_FACTORS, SCENES, TrainConfig, apply_overrides
from mjx_quad.xla_flags import apply_default_xla_flags


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m mjx_quad.evaluate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--checkpoint", required=True, help="run directory or one checkpoint step directory")
    p.add_argument("--env", default=None, help=f"scene ({', '.join(SCENES)}); default: the training scene")
    p.add_argument("--episodes", type=int, default=32, help="episodes per seed, run in parallel (default 32)")
    p.add_argument("--seeds", type=int, default=None, help="how many of the checkpoint's trained seeds (default all)")
    p.add_argument("--max-steps", type=int, default=None, help="episode length cap (default: the env's, 999)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--deterministic", dest="deterministic", action="store_true", default=True,
                       help="act with the Gaussian mean (default)")  # fmt: skip
    group.add_argument("--stochastic", dest="deterministic", action="store_false", help="sample actions")
    p.add_argument("--randomize", action="store_true", help="keep domain randomisation on")
    p.add_argument("--randomize-only", type=lambda v: tuple(v.split(",")), default=None, metavar="FACTOR[,FACTOR]",
                   help=f"randomise only these factors ({', '.join(RANDOMIZATION_FACTORS)}) over their "
                        "training ranges; the rest stay nominal")  # fmt: skip
    p.add_argument("--eval-seed", type=int, default=1234, help="seed of the evaluation layouts")
    p.add_argument("--video", default=None, help="write seed 0, episode 0 as .gif (or .mp4 with imageio-ffmpeg)")
    p.add_argument("--json", default=None, help="write the results as JSON here")
    p.add_argument("scene_overrides", nargs="*", metavar="env.scene.FIELD=VALUE",
                   help="change the evaluation scene's layout, e.g. env.scene.wall_y=3.1 (walls on `flat`), "
                        "env.scene.obstacle=none, env.scene.num_goals=0; the robot, camera, reward and "
                        "observations stay the trained ones")  # fmt: skip
    return p


def evaluate(checkpoint: str, env_name: str | None = None, episodes: int = 32, seeds: int | None = None,
             max_steps: int | None = None, deterministic: bool = True, randomize: bool = False,
             eval_seed: int = 1234, record: bool = False, scene_overrides: tuple[str, ...] = (),
             randomize_only: tuple[str, ...] | None = None) -> dict:  # fmt: skip
    """Runs the evaluation; returns {"per_seed": [...], "summary": {...}, "spread": "seeds" or "episodes",
    "trajectory": ... if record}. Each metric is {"mean", "std", "n"}: per seed over its episodes; in the
    summary over seeds, or over episodes when there is one seed. `scene_overrides` ("env.scene.FIELD=VALUE")
    change the named scene's layout, as probes of what a policy reacts to (walls on `flat`, say).
    `randomize_only` turns randomisation on for those factors alone, the rest at the nominal robot."""
    import jax

    from mjx_quad.checkpoint import load_policy

    for flag, value in (("--episodes", episodes), ("--seeds", seeds), ("--max-steps", max_steps)):
        if value is not None and value <= 0:
            raise ValueError(f"{flag}={value} must be > 0")
    if env_name is not None and env_name not in SCENES:
        raise ValueError(f"unknown env {env_name!r}; valid: {', '.join(SCENES)}")
    for item in scene_overrides:  # the policy was trained on this robot, camera and observation layout
        if not item.strip().startswith("env.scene."):
            raise ValueError(f"override {item!r}: evaluation may change only the scene (env.scene.FIELD=VALUE)")
    first = load_policy(checkpoint, 0, deterministic)
    train_cfg = first.config
    env_name = env_name or train_cfg.env.scene_name
    env_cfg = dataclasses.replace(train_cfg.env, scene_name=env_name, scene=SCENES[env_name])
    # Keep the trained robot and camera; evaluate on the named scene at its full obstacle density.
    # Applied on the run config, so errors name the full path (env.scene.FIELD).
    env_cfg = apply_overrides(dataclasses.replace(train_cfg, env=env_cfg), [
        f"env.randomization.enabled={randomize}", "env.curriculum.enabled=False", *scene_overrides]).env  # fmt: skip
    if randomize_only is not None:
        env_cfg = dataclasses.replace(env_cfg, randomization=env_cfg.randomization.only(randomize_only, env_cfg.robot))
    env_cfg.validate()
    steps = env_cfg.termination.episode_length if max_steps is None else max_steps
    if steps > env_cfg.termination.episode_length:
        raise ValueError(f"--max-steps={steps} exceeds the episode length {env_cfg.termination.episode_length}")
    num_seeds = seeds or train_cfg.train.num_seeds
    if num_seeds > train_cfg.train.num_seeds:
        raise ValueError(f"--seeds={num_seeds}: the checkpoint holds {train_cfg.train.num_seeds} seed(s)")

    # The train section (seeds, logging) does not change the program: keyed without it, the seed
    # groups of one setting (experiments/common.seed_groups) share one compiled evaluation.
    env, run = _eval_program(dataclasses.replace(train_cfg, train=TrainConfig()), env_cfg, episodes, steps, deterministic)
    per_seed, trajectory = [], None
    for s in range(num_seeds):
        policy = first if s == 0 else load_policy(checkpoint, s, deterministic)
        totals, state0, frames = jax.device_get(
            run(policy.params, policy.normalizer, jax.random.PRNGKey(eval_seed + s))
        )
        per_seed.append(_summarise(totals, env))
        if record and s == 0:
            trajectory = {"state0": state0, "frames": frames}
    spread = "seeds" if num_seeds > 1 else "episodes"
    summary = summary_over_seeds(per_seed)
    out = {"checkpoint": str(checkpoint), "step": first.step, "train_env": train_cfg.env.scene_name, "env": env_name,
           "backbone": train_cfg.model.backbone, "episodes": episodes, "seeds": num_seeds, "steps": steps,
           "deterministic": deterministic, "randomize": env_cfg.randomization.enabled,
           "randomize_only": None if randomize_only is None else list(randomize_only),
           "scene_overrides": list(scene_overrides),
           "eval_seed": eval_seed, "per_seed": per_seed, "spread": spread, "summary": summary}  # fmt: skip
    if record:
        out["trajectory"] = trajectory
        out["env_object"] = env
    return out


@functools.lru_cache(maxsize=8)
def _eval_program(train_cfg, env_cfg, episodes: int, steps: int, deterministic: bool):
    """(env, jitted `run(params, normalizer, rng) -> (totals, first state, frames of env 0)`); cached per
    configuration so several seeds or checkpoints of one setting compile once."""
    import jax
    import jax.numpy as jnp

    from mjx_quad.envs import make_env
    from mjx_quad.models.policies import make_policy

    env = make_env(env_cfg.scene_name, env_cfg)
    ac = make_policy(train_cfg.model, env.observation_shapes["proprio"][0], env.observation_shapes["depth"], env.action_size)
    clip = train_cfg.ppo.obs_clip if train_cfg.ppo.normalize_observations else None

    temporal = ac.initial_carry is not None

    def act(params, norm, obs, key, carry, start):
        proprio = (obs["proprio"] - norm["mean"]) / norm["std"]
        proprio = jnp.clip(proprio, -clip, clip) if clip is not None else proprio
        nobs = {"proprio": proprio, "depth": obs["depth"]}
        if temporal:  # recurrent: hand the SSM state on, reset where an episode starts
            seq = jax.tree.map(lambda x: x[:, None], nobs)
            mean, log_std, carry = ac.policy_sequence(params, seq, carry, start[:, None])
            mean = mean[:, 0]
        else:
            mean, log_std = ac.policy_apply(params, nobs)
        if not deterministic:
            mean = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
        return jnp.clip(mean, -1.0, 1.0), carry

    @jax.jit
    def run(params, norm, rng):
        k_reset, k_act = jax.random.split(rng)
        states = jax.vmap(env.reset)(jax.random.split(k_reset, episodes))

        def body(carry, key):
            states, finished, totals, policy_carry, start = carry
            action, policy_carry = act(params, norm, states.obs, key, policy_carry, start)
            nxt = jax.vmap(env.step)(states, action)
            first_end = (nxt.done > 0) & ~finished
            totals = {k: jnp.where(first_end, nxt.metrics[k], v) for k, v in totals.items()}
            # Episodes still running at the cap: their totals so far.
            live = {"return": nxt.info.episode.reward, "distance": nxt.data.qpos[:, 0] - nxt.info.episode.start_x,
                    "collisions": nxt.info.episode.collisions, "spheres": nxt.info.episode.spheres,
                    "fell": jnp.zeros(episodes), "length": nxt.info.episode.length.astype(jnp.float32)}  # fmt: skip
            finished = finished | first_end
            frame = (nxt.data.qpos[0], nxt.info.layout.box_center[0], nxt.info.layout.goal_active[0],
                     nxt.obs["depth"][0], finished[0])  # fmt: skip
            return (nxt, finished, totals, policy_carry, nxt.done > 0), (live, frame)

        zeros = {k: jnp.zeros(episodes) for k in ("return", "distance", "collisions", "spheres", "fell", "length")}
        policy_carry = ac.initial_carry(episodes)["policy"] if temporal else None
        init = (states, jnp.zeros(episodes, bool), zeros, policy_carry, jnp.ones(episodes, bool))
        (_, finished, totals, _, _), (live, frames) = jax.lax.scan(body, init, jax.random.split(k_act, steps))
        last = jax.tree.map(lambda x: x[-1], live)
        totals = {k: jnp.where(finished, v, last[k]) for k, v in totals.items()}
        return totals, jax.tree.map(lambda x: x[0], states), frames

    return env, run


def summary_over_seeds(per_seed: list[dict]) -> dict:
    """The summary of per-seed statistics (each metric {"mean", "std", "n"} over one seed's episodes).

    Over seeds the spread is that of the per-seed means (the paper's 10-seed tables); one seed has
    no spread over seeds, so its summary keeps the spread over episodes."""
    if len(per_seed) == 1:
        return per_seed[0]
    return {k: _mean_std([p[k]["mean"] for p in per_seed]) for k in per_seed[0]}


def pool_over_episodes(parts: list[dict]) -> dict:
    """One seed's statistics over the episodes of several evaluations of it (each a per-seed dict as
    `_summarise` writes it, over disjoint episodes: other layout seeds). Exact, since each metric
    holds the count, mean and population std of its episodes; the fall rate, one fraction per part,
    is weighted by the part's episodes (its distance count)."""
    out = {}
    for k in parts[0]:
        if k == "fall_rate":
            w = np.asarray([p["distance"]["n"] for p in parts], float)
            out[k] = {"mean": float(np.dot(w, [p[k]["mean"] for p in parts]) / w.sum()), "std": 0.0, "n": 1}
            continue
        got = [p[k] for p in parts if p[k]["n"] > 0]
        if not got:
            out[k] = {"mean": None, "std": None, "n": 0}
            continue
        n = np.asarray([g["n"] for g in got], float)
        mean = np.asarray([g["mean"] for g in got])
        second = np.asarray([g["std"] for g in got]) ** 2 + mean**2  # E[x^2] of each part
        m = float(np.dot(n, mean) / n.sum())
        out[k] = {"mean": m, "std": float(np.sqrt(max(np.dot(n, second) / n.sum() - m * m, 0.0))), "n": int(n.sum())}
    return out


def _mean_std(values) -> dict:
    values = [v for v in values if v is not None]
    if not values:
        return {"mean": None, "std": None, "n": 0}
    a = np.asarray(values, float)
    return {"mean": float(a.mean()), "std": float(a.std()), "n": len(values)}


def _summarise(totals: dict, env) -> dict:
    """Per-seed statistics over episodes, in the paper's conventions."""
    t = {k: np.asarray(v, float) for k, v in totals.items()}
    collided = t["collisions"] > 0
    has_obstacles = env.scene.obstacle != "none" or env.scene.wall_y > 0
    return {
        "return": _mean_std(t["return"]),
        "collision_times": _mean_std(t["collisions"][collided]) if has_obstacles else _mean_std([]),
        "distance": _mean_std(t["distance"]),
        "spheres": _mean_std(t["spheres"]),
        "fall_rate": _mean_std([t["fell"].mean()]),
        "episode_length": _mean_std(t["length"]),
    }


def format_table(result: dict) -> str:
    s = result["summary"]

    def cell(k):
        v = s[k]
        if v["mean"] is None:
            return "--"
        return f"{v['mean']:.2f}" if v["n"] == 1 else f"{v['mean']:.2f} +/- {v['std']:.2f}"  # one value: no spread

    head = f"{result['backbone']} trained on {result['train_env']}, evaluated on {result['env']} " \
           f"({result['seeds']} seed(s) x {result['episodes']} episodes, {result['steps']} steps, " \
           f"{'deterministic' if result['deterministic'] else 'stochastic'})"  # fmt: skip
    if result.get("randomize_only") is not None:
        head += f", randomising {', '.join(result['randomize_only'])} only"
    elif result.get("randomize"):
        head += ", with domain randomisation"
    if result.get("scene_overrides"):
        head += f", with {' '.join(result['scene_overrides'])}"
    rows = [("Return", cell("return")), ("Collision Times", cell("collision_times")),
            ("Distance Moved (m)", cell("distance")), ("Spheres collected", cell("spheres")),
            ("Fall rate", cell("fall_rate")), ("Episode length", cell("episode_length"))]  # fmt: skip
    width = max(len(r[0]) for r in rows)
    over = "over seeds of the per-seed episode means" if result["spread"] == "seeds" else "over episodes"
    note = f"(mean +/- std {over}; Collision Times over episodes with >= 1 collision)"
    return "\n".join([head, *(f"  {a:<{width}}  {b}" for a, b in rows), note])


def write_video(result: dict, path: str, size: int = 320) -> None:
    """Third-person MuJoCo render of seed 0 / episode 0 beside its depth stack."""
    import mujoco

    env, traj = result["env_object"], result["trajectory"]
    qpos, boxes, goals, depth, finished = traj["frames"]
    state0 = traj["state0"]
    try:
        renderer = None
        frames = []
        for t in range(len(qpos)):
            if t > 0 and finished[t - 1]:
                break
            layout = state0.info.layout.replace(box_center=boxes[t], goal_active=goals[t])
            st = state0.replace(data=state0.data.replace(qpos=qpos[t]), info=state0.info.replace(layout=layout))
            m, d = env.to_mujoco(st)
            if renderer is None:
                renderer = mujoco.Renderer(m, size, size)
            cam = mujoco.MjvCamera()
            cam.type, cam.lookat[:], cam.distance, cam.azimuth, cam.elevation = (
                mujoco.mjtCamera.mjCAMERA_FREE, qpos[t][:3], 2.5, 0.0, -25.0)  # fmt: skip
            renderer.update_scene(d, camera=cam)
            rgb = renderer.render()
            frames.append(np.concatenate([rgb, _depth_panel(depth[t], size)], axis=1))
    except Exception as e:  # no GL context on this machine, most likely
        gl = os.environ.get("MUJOCO_GL", "glfw")
        raise RuntimeError(f"cannot render a video with MUJOCO_GL={gl} here ({type(e).__name__}: {e})") from None
    _save_frames(frames, path, fps=int(round(1 / env.config.robot.ctrl_dt)))


def _depth_panel(stack: np.ndarray, size: int) -> np.ndarray:
    """(F, H, W) normalised depth -> (size, size, 3) uint8 grid, newest frame top-left."""
    f = stack.shape[0]
    cols = int(np.ceil(np.sqrt(f)))
    rows = int(np.ceil(f / cols))
    h, w = stack.shape[1:]
    grid = np.zeros((rows * h, cols * w))
    for i in range(f):
        grid[(i // cols) * h:(i // cols + 1) * h, (i % cols) * w:(i % cols + 1) * w] = stack[i]
    lo, hi = -3.0, 1.2  # normalised range of [0.3, 10] m
    img = (255 * np.clip((grid - lo) / (hi - lo), 0, 1)).astype(np.uint8)
    ry, rx = size // img.shape[0] or 1, size // img.shape[1] or 1
    img = np.kron(img, np.ones((ry, rx), np.uint8))
    out = np.zeros((size, size), np.uint8)
    out[: img.shape[0], : img.shape[1]] = img[:size, :size]
    return np.repeat(out[:, :, None], 3, axis=2)


def _save_frames(frames, path: str, fps: int) -> None:
    """Writes `frames` to a temporary file beside `path`, then renames it: never a partial video."""
    stem, ext = os.path.splitext(path)
    tmp = f"{stem}.partial{ext}"
    try:
        if ext == ".gif":
            from PIL import Image

            images = [Image.fromarray(f) for f in frames[::2]]
            images[0].save(tmp, save_all=True, append_images=images[1:], duration=int(2000 / fps), loop=0)
        else:
            try:
                import imageio.v2 as imageio
            except ImportError:
                raise RuntimeError(f"writing {path!r} needs imageio[ffmpeg]; use a .gif path instead") from None
            imageio.mimwrite(tmp, frames, fps=fps)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


VIDEO_FORMATS = (".gif", ".mp4")


def main(argv: list[str] | None = None) -> int:
    apply_default_xla_flags()
    args = build_parser().parse_intermixed_args(argv)  # overrides may sit between options
    from mjx_quad.checkpoint import CheckpointError, write_text_atomic

    if args.video:
        if not args.video.endswith(VIDEO_FORMATS):
            print(f"error: --video {args.video!r}: unknown format; valid: {', '.join(VIDEO_FORMATS)}", file=sys.stderr)
            return 2
        # Headless offscreen rendering; MuJoCo picks its GL backend when first imported (not yet here).
        os.environ.setdefault("MUJOCO_GL", "egl")
    for flag, path in (("--video", args.video), ("--json", args.json)):  # checked before minutes of evaluation
        if problem := output_file_problem(flag, path):
            print(f"error: {problem}", file=sys.stderr)
            return 2

    try:
        result = evaluate(args.checkpoint, args.env, args.episodes, args.seeds, args.max_steps, args.deterministic,
                          args.randomize, args.eval_seed, record=bool(args.video),
                          scene_overrides=tuple(args.scene_overrides), randomize_only=args.randomize_only)  # fmt: skip
    except (CheckpointError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(format_table(result))
    if args.json:
        write_text_atomic(args.json, json.dumps({k: v for k, v in result.items() if k not in ("trajectory", "env_object")}, indent=2))
    if args.video:
        try:
            write_video(result, args.video)
        except RuntimeError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        print(f"video: {args.video}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
