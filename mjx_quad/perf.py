"""Measurements behind `python -m mjx_quad.bench`: every timing is one jitted program, compiled
first (compile time reported on its own), warmed up, then the median of several runs."""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import re
import statistics
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from mjx_quad.config import PRESETS, RunConfig, apply_overrides, with_scene
from mjx_quad.envs import make_env


def device_name() -> str:
    dev = jax.devices()[0]
    if dev.platform == "cpu":
        return f"CPU ({_cpu_model()}, {os.cpu_count()} cores, {jax.device_count()} device)"
    return getattr(dev, "device_kind", dev.platform)


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


@dataclasses.dataclass
class Timing:
    compile_s: float
    median_s: float
    runs_s: list[float]


def time_jitted(fn: Callable, *args, repeats: int = 5, warmup: int = 1) -> Timing:
    """Compiles `fn` for `args`, then times `repeats` calls (after `warmup`) with block_until_ready."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    for _ in range(warmup):
        jax.block_until_ready(compiled(*args))
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        runs.append(time.perf_counter() - t0)
    return Timing(compile_s, statistics.median(runs), runs)


def record(name: str, batch: int, figure: float, unit: str, timing: Timing | None = None, **extra) -> dict:
    rec = {"name": name, "device": device_name(), "date": time.strftime("%Y-%m-%d", time.gmtime()),
           "batch": batch, "figure": figure, "unit": unit}  # fmt: skip
    if timing is not None:
        rec["compile_s"] = round(timing.compile_s, 2)
        rec["median_s"] = timing.median_s
    rec.update(extra)
    return rec


def run_config(scene: str, overrides: list[str] = (), preset: str = "paper") -> RunConfig:
    return apply_overrides(PRESETS[preset](with_scene(RunConfig(), scene)), list(overrides))


# --------------------------------------------------------------------------------------------------
# env: control steps per second
# --------------------------------------------------------------------------------------------------


def bench_env(scene: str, num_envs: int, steps: int, depth: bool, overrides=(), repeats: int = 3) -> dict:
    """Control steps/s of `steps` batched env steps (random actions) in one lax.scan."""
    cfg = run_config(scene, [f"env.depth.enabled={depth}", *overrides])
    env = make_env(scene, cfg.env)
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), num_envs))
    step = jax.vmap(env.step)

    def rollout(states, rng):
        def body(s, key):
            action = 0.3 * jax.random.normal(key, (num_envs, env.action_size))
            s = step(s, action)
            return s, s.reward.mean()

        return jax.lax.scan(body, states, jax.random.split(rng, steps))

    timing = time_jitted(rollout, states, jax.random.PRNGKey(1), repeats=repeats)
    name = f"env/{scene}/{'physics+depth' if depth else 'physics'}"
    return record(name, num_envs, num_envs * steps / timing.median_s, "control steps/s", timing, steps=steps)


# --------------------------------------------------------------------------------------------------
# depth: frames per second, ours vs vmap(mjx.ray)
# --------------------------------------------------------------------------------------------------


def _posed_states(env, num_envs: int, seed: int = 0):
    """Reset states with the robot yawed and pitched a little, so cameras look in many directions."""
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(seed), num_envs))
    k1, k2 = jax.random.split(jax.random.PRNGKey(seed + 1))
    yaw = jax.random.uniform(k1, (num_envs,), minval=-0.6, maxval=0.6)
    pitch = jax.random.uniform(k2, (num_envs,), minval=-0.1, maxval=0.1)
    quat = jnp.stack([jnp.cos(yaw / 2) * jnp.cos(pitch / 2), -jnp.sin(yaw / 2) * jnp.sin(pitch / 2),
                      jnp.cos(yaw / 2) * jnp.sin(pitch / 2), jnp.sin(yaw / 2) * jnp.cos(pitch / 2)], -1)  # fmt: skip
    qpos = states.data.qpos.at[:, 3:7].set(quat)
    return states.replace(data=states.data.replace(qpos=qpos))


def bench_depth(scene: str, num_envs: int, overrides=(), repeats: int = 5, baseline: bool = True) -> list[dict]:
    """64x64 (config) frames/s of our caster, and of vmap(mjx.ray) over the same scene."""
    cfg = run_config(scene, overrides)
    env = make_env(scene, cfg.env)
    states = _posed_states(env, num_envs)
    render = jax.vmap(env.render_depth)
    ours = time_jitted(lambda s: render(s), states, repeats=repeats)
    d = cfg.env.depth
    extra = {}
    if env.grid is not None:  # share of pixels whose heightfield walk ran out of steps
        extra["hfield_fallback_fraction"] = float(jnp.mean(jax.jit(jax.vmap(env.hfield_fallback_mask))(states)))
        extra["hfield_steps"] = d.hfield_steps
    out = [record(f"depth/{scene}/ours", num_envs, num_envs / ours.median_s, "frames/s", ours,
                  resolution=f"{d.height}x{d.width}", **extra)]  # fmt: skip
    if baseline:
        mjx_fps, mjx_timing = _mjx_ray_fps(env, states, repeats=max(1, repeats // 2))
        out.append(record(f"depth/{scene}/vmap(mjx.ray)", num_envs, mjx_fps, "frames/s", mjx_timing,
                          resolution=f"{d.height}x{d.width}", ratio_ours_over_baseline=(num_envs / ours.median_s) / mjx_fps,
                          note="mjx.ray skips heightfields" if env.grid is not None else ""))  # fmt: skip
    return out


def _mjx_ray_fps(env, states, repeats: int) -> tuple[float, Timing]:
    """The baseline: MJX's own ray caster, one ray per pixel, vmapped over pixels and environments,
    on the full model (every obstacle and goal as a geom) with the robot's geoms excluded by group."""
    from mjx_quad._mjx import mjx
    from mjx_quad.envs.scenes import mocap_ids

    model = env._full_model.__copy__()
    robot_geoms = model.geom_bodyid >= 1
    robot_geoms &= np.isin(model.geom_bodyid, env._robot_bodies)
    model.geom_group[robot_geoms] = 3
    mx = mjx.put_model(model)
    mocap_obst = mocap_ids(model, "obstacle_")
    mocap_goal = mocap_ids(model, "goal_")
    layout = states.info.layout
    n = states.reward.shape[0]
    park = jnp.array([0.0, 0.0, -50.0])

    def make_data(qpos, centers, active, goals, goal_active):
        mocap = jnp.zeros((model.nmocap, 3))
        if len(mocap_obst):
            mocap = mocap.at[mocap_obst].set(jnp.where(active[:, None], centers, park))
        if len(mocap_goal):
            mocap = mocap.at[mocap_goal].set(jnp.where(goal_active[:, None], goals, park))
        dd = mjx.make_data(mx).replace(qpos=qpos, mocap_pos=mocap)
        return mjx.kinematics(mx, dd)

    centers = layout.box_center if env.scene.obstacle == "pillar" else layout.sphere_center
    active = layout.box_active if env.scene.obstacle == "pillar" else layout.sphere_active
    datas = jax.jit(jax.vmap(make_data))(states.data.qpos, centers, active, layout.goal_center, layout.goal_active)
    rays = env._rays.reshape(-1, 3)
    far = env.config.depth.far
    groups = (1, 1, 1, 0, 0, 0)

    def render(data, qpos):
        cam_pos, cam_mat = env._camera_pose(qpos)
        dirs = rays @ cam_mat.T
        dist, _ = jax.vmap(lambda v: mjx.ray(mx, data, cam_pos, v, groups))(dirs)
        return jnp.where(dist < 0, far, dist)

    timing = time_jitted(jax.vmap(render), datas, states.data.qpos, repeats=repeats)
    return n / timing.median_s, timing


# --------------------------------------------------------------------------------------------------
# train: end-to-end env steps per second, and where the time goes
# --------------------------------------------------------------------------------------------------


def bench_train(scene: str, backbone: str, overrides=(), iterations: int = 3, breakdown: bool = True) -> list[dict]:
    """Env-steps/s of the whole PPO iteration (rollout + GAE + SGD), plus programs that stop earlier
    (physics only; + depth; + policy forward) whose differences say where the time goes."""
    from mjx_quad.models.policies import make_policy
    from mjx_quad.ppo.train_step import make_train_chunk

    cfg = run_config(scene, [f"model.backbone={backbone}", *overrides])
    if backbone == "proprio_only":
        cfg = apply_overrides(cfg, ["env.depth.enabled=False"])
    env = make_env(scene, cfg.env)
    ac = make_policy(cfg.model, env.observation_shapes["proprio"][0], env.observation_shapes["depth"], env.action_size)
    init, chunk = make_train_chunk(env, ac, cfg)
    state = init(jax.random.split(jax.random.PRNGKey(0), cfg.train.num_seeds))
    t0 = time.perf_counter()
    compiled = chunk.lower(state).compile()
    compile_s = time.perf_counter() - t0
    state, _ = compiled(state)  # warm-up
    jax.block_until_ready(state)
    runs = []
    for _ in range(iterations):
        t0 = time.perf_counter()
        state, metrics = compiled(state)
        jax.block_until_ready(state)
        runs.append(time.perf_counter() - t0)
    steps = cfg.ppo.samples_per_iteration * cfg.train.iterations_per_call * cfg.train.num_seeds
    median = statistics.median(runs)
    name = f"train/{scene}/{backbone}" + (f"/{cfg.train.num_seeds}seeds" if cfg.train.num_seeds > 1 else "")
    out = [record(name, cfg.ppo.num_envs, steps / median, "env steps/s",
                  Timing(compile_s, median, runs), samples_per_iteration=cfg.ppo.samples_per_iteration,
                  seeds=cfg.train.num_seeds, overrides=list(overrides))]  # fmt: skip
    if breakdown:
        out[0]["breakdown_s_per_iteration"] = _breakdown(env, ac, cfg, state, median / cfg.train.iterations_per_call)
    return out


def _breakdown(env, ac, cfg, state, iteration_s: float) -> dict:
    """Seconds per iteration in physics, depth, network forward (rollout) and the PPO update."""
    from mjx_quad.ppo.rollout import values_where
    from mjx_quad.ppo.train_step import normalize_obs

    n, T = cfg.ppo.num_envs, cfg.ppo.unroll_length
    env_state = jax.tree.map(lambda x: x[0], state.env_state)
    params = jax.tree.map(lambda x: x[0], state.params)
    normalizer = jax.tree.map(lambda x: x[0], state.normalizer)
    blind = make_env(env.scene_name, apply_overrides(cfg.env, ["depth.enabled=False"]))

    def env_only(e):
        def run(s, key):
            def body(s, k):
                s = jax.vmap(e.step)(s, 0.3 * jax.random.normal(k, (n, e.action_size)))
                return s, s.reward.mean()

            return jax.lax.scan(body, s, jax.random.split(key, T))

        return run

    def with_policy(s, key):
        def body(s, k):
            nobs = normalize_obs(normalizer, s.obs, cfg.ppo.obs_clip)
            mean, log_std, v = ac.policy_value_apply(params, nobs)
            s = jax.vmap(env.step)(s, mean + jnp.exp(log_std) * jax.random.normal(k, mean.shape))
            final = normalize_obs(normalizer, s.final_obs, cfg.ppo.obs_clip)  # as the rollout bootstraps
            v = v + values_where(lambda o: ac.value_apply(params, o), final, s.truncated, cfg.ppo.bootstrap_group)
            return s, v.mean()

        return jax.lax.scan(body, s, jax.random.split(key, T))

    key = jax.random.PRNGKey(3)
    t_phys = time_jitted(env_only(blind), env_state, key, repeats=3).median_s
    t_env = time_jitted(env_only(env), env_state, key, repeats=3).median_s if cfg.env.depth.enabled else t_phys
    t_roll = time_jitted(with_policy, env_state, key, repeats=3).median_s
    return {
        "physics": t_phys, "depth": max(0.0, t_env - t_phys), "network_rollout": max(0.0, t_roll - t_env),
        "update": max(0.0, iteration_s - t_roll), "iteration": iteration_s,
    }


def bench_latency(backbone: str, repeats: int = 200) -> dict:
    """Batch-1 policy inference latency (deterministic action) on the default device."""
    from mjx_quad.models.policies import make_policy

    cfg = RunConfig()
    ac = make_policy(cfg.model.__class__(backbone=backbone), 93, cfg.env.depth.shape, 12)
    params = ac.init(jax.random.PRNGKey(0))
    obs = {"proprio": jnp.zeros((1, 93)), "depth": jnp.zeros((1, *cfg.env.depth.shape))}
    fn = jax.jit(lambda p, o: ac.policy_apply(p, o)[0])
    jax.block_until_ready(fn(params, obs))
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(params, obs))
        runs.append(time.perf_counter() - t0)
    ms = 1000 * statistics.median(runs)
    return record(f"latency/{backbone}", 1, ms, "ms", p90_ms=1000 * float(np.percentile(runs, 90)))


def print_table(records: list[dict]) -> None:
    rows = [(r["name"], str(r["batch"]), f"{r['figure']:,.1f}", r["unit"], f"{r['compile_s']:.1f}" if "compile_s" in r else "",
             f"{r['ratio_ours_over_baseline']:.1f}x" if "ratio_ours_over_baseline" in r else "") for r in records]  # fmt: skip
    head = ("measurement", "batch", "figure", "unit", "compile s", "vs baseline")
    widths = [max(len(x) for x in col) for col in zip(head, *rows)]
    for row in (head, tuple("-" * w for w in widths), *rows):
        print("  ".join(x.ljust(w) for x, w in zip(row, widths)))


def emit(rec: dict) -> dict:
    print(json.dumps(rec, default=float), flush=True)
    return rec



# --------------------------------------------------------------------------------------------------
# model: forward / forward+backward per backbone, and the token-count sweep
# --------------------------------------------------------------------------------------------------


def bench_model(backbone: str, batch: int, repeats: int = 10, overrides=()) -> list[dict]:
    """Actor+critic forward (a rollout step) and PPO-loss forward+backward (an SGD step) at the
    paper's input sizes, with the compiled program's device memory."""
    from mjx_quad.complexity import memory_bytes_of
    from mjx_quad.models.policies import make_policy

    cfg = apply_overrides(RunConfig(), [f"model.backbone={backbone}", *overrides])
    d = cfg.env.depth
    ac = make_policy(cfg.model, 93, d.shape, 12)
    params = ac.init(jax.random.PRNGKey(0))
    k1, k2 = jax.random.split(jax.random.PRNGKey(1))
    obs = {"proprio": jax.random.normal(k1, (batch, 93)), "depth": jax.random.normal(k2, (batch, *d.shape))}

    def forward(p, o):
        mean, _, value = ac.policy_value_apply(p, o)
        return mean, value

    def loss(p, o):
        mean, log_std, value = ac.policy_value_apply(p, o)
        return jnp.mean(mean**2) + jnp.mean(log_std) + jnp.mean(value**2)

    out = []
    for name, fn in (("forward", forward), ("forward+backward", jax.grad(loss))):
        timing = time_jitted(fn, params, obs, repeats=repeats)
        mem = memory_bytes_of(jax.jit(fn).lower(params, obs).compile()) / 2**20
        out.append(record(f"model/{backbone}/{name}", batch, batch / timing.median_s, "samples/s", timing,
                          ms=1000 * timing.median_s, compiled_memory_mb=mem))  # fmt: skip
    return out


def bench_token_sweep(quick: bool) -> list[dict]:
    """One SSD-Mamba2 layer (chunked and associative scan) vs one attention layer, width 128."""
    from mjx_quad.complexity import scaling_sweep
    from mjx_quad.models.config import ModelConfig

    tokens, batch = ((17, 65), 2) if quick else ((17, 65, 257, 1025, 4097), 64)
    rows = scaling_sweep(tokens, batch, 3 if quick else 10, ModelConfig(), with_forward=not quick)
    return [record(f"tokens/{r['layer']}/{r['tokens']}", r["batch"], r["train_ms"] if r["train_ms"] is not None
                   else float("nan"), "ms fwd+bwd", forward_ms=r["forward_ms"], train_mb=r["train_mb"]) for r in rows]  # fmt: skip


# --------------------------------------------------------------------------------------------------
# report: the targets next to the measurements, from saved JSON lines
# --------------------------------------------------------------------------------------------------

# (measurement pattern, what is compared, ">=" or "<=", bound, the target as the issue states it,
#  the card it names or None): a figure from another card is no verdict on a target that names one.
TARGETS = (
    (r"env/thin/physics$", "figure", ">=", 200_000, ">= 200k control steps/s (4096+ envs)", None),
    (r"depth/(thin|sphere)/ours$", "figure", ">=", 1_000_000, ">= 1M frames/s", None),
    (r"depth/(thin|sphere)/vmap\(mjx\.ray\)$", "ratio_ours_over_baseline", ">=", 10, "ours >= 10x vmap(mjx.ray)", None),
    (r"depth/rugged/ours$", "figure", ">=", 500_000, ">= 500k frames/s", None),
    (r"train/thin/ssd_mamba2(/\d+seeds)?$", "figure", ">=", 100_000, ">= 100k env steps/s on one H100", "H100"),
    (r"train/", "compile_s", "<=", 60, "training step compiles in <= 60 s", None),
    (r"latency/", "figure", "<=", None, "<= 1 ms on GPU, <= 5 ms on CPU", None),
)


def _target_rows(rec: dict) -> list[tuple[str, str]]:
    """[(target text, 'met' / 'missed')] of every target that applies to `rec`."""
    rows = []
    for pattern, field, op, bound, text, card in TARGETS:
        if not re.search(pattern, rec["name"]) or field not in rec:
            continue
        if pattern.startswith("env/") and rec["batch"] < 4096:
            continue
        # The target applies, but this record can give it no verdict:
        if card and card not in rec["device"]:
            rows.append((text, f"n/a (measured on {rec['device']})"))
            continue
        if field == "compile_s" and rec.get("compile_cached"):
            rows.append((text, "n/a (compile was a cache hit)"))
            continue
        if bound is None:  # latency: the bound depends on the device
            bound = 5.0 if rec["device"].startswith("CPU") else 1.0
        value = rec[field]
        met = value >= bound if op == ">=" else value <= bound
        rows.append((text, "met" if met else "missed"))
    return rows


def _token_rows(records: list[dict]) -> list[list[str]]:
    """SSD-Mamba2 (chunked) vs attention at every token count >= 1025 both were swept at (same
    device and date): attention's memory and time over SSD's."""
    sweep = {}
    for r in records:
        if r["name"].startswith("tokens/"):
            _, layer, tokens = r["name"].split("/")
            sweep[(r["device"], r.get("date", ""), layer, int(tokens))] = r
    rows = []
    for device, date, layer, tokens in sorted(sweep):
        if layer != "mamba2_chunked" or (device, date, "attention", tokens) not in sweep or tokens < 1025:
            continue
        ssd, att = sweep[(device, date, layer, tokens)], sweep[(device, date, "attention", tokens)]
        mem = att["train_mb"] / ssd["train_mb"] if ssd.get("train_mb") else float("nan")
        speed = att["figure"] / ssd["figure"] if ssd["figure"] else float("nan")
        met = "met" if mem >= 4 and speed > 1 else "missed"
        rows.append([f"tokens {tokens}: attention / SSD-Mamba2 memory {mem:.1f}x, time {speed:.1f}x", "", "", "",
                     device, date, ">= 4x less memory, faster", met])  # fmt: skip
    return rows


REQUIRED_KEYS = ("name", "batch", "figure", "unit", "device")


def _measurement(line: str, where: str) -> dict:
    """One record of a JSON-lines file written by `bench --out`; ValueError naming `where` if not."""
    try:
        rec = json.loads(line)
    except json.JSONDecodeError:
        raise ValueError(f"{where} is not a JSON line written by `bench --out`") from None
    missing = [k for k in REQUIRED_KEYS if not isinstance(rec, dict) or k not in rec]
    if missing:
        raise ValueError(f"{where} is not a bench measurement: no {', '.join(missing)}")
    return rec


def report(paths: list[str]) -> str:
    """Markdown table of every record in the JSON-lines files `paths`, with the targets they meet."""
    records = []
    for path in paths:
        fallback = re.match(r"(\d{4}-\d{2}-\d{2})", os.path.basename(path))
        with open(path) as f:
            for number, line in enumerate(f, 1):
                if line.strip():
                    rec = _measurement(line, f"{path}:{number}")
                    rec.setdefault("date", fallback.group(1) if fallback else "")
                    records.append(rec)
    if not records:
        raise ValueError(f"no measurements in {', '.join(paths)}")
    head = ["measurement", "batch", "figure", "unit", "device", "date", "target", "status"]
    rows = []
    for r in records:
        figure = f"{r['figure']:,.1f}" if isinstance(r["figure"], (int, float)) else str(r["figure"])
        if "ratio_ours_over_baseline" in r:
            figure += f" (ours {r['ratio_ours_over_baseline']:.1f}x)"
        if "compile_s" in r:
            figure += f", compile {r['compile_s']:.1f} s"
        targets = _target_rows(r) or [("", "")]
        name = r["name"] + (f" ({', '.join(r['overrides'])})" if r.get("overrides") else "")
        if r.get("code"):  # set by hand when one call timed two versions of the package side by side
            name += f" [code {r['code']}]"
        for text, status in targets:
            rows.append([name, str(r["batch"]), figure, r["unit"], r["device"], r["date"], text, status])
    rows += _token_rows(records)
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines) + "\n"
