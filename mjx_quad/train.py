"""`python -m mjx_quad.train`: train a policy with PPO on an MJX scene.

    python -m mjx_quad.train --env rugged                       # the paper's setting on rugged
    python -m mjx_quad.train --env thin --model transformer --num-seeds 10
    python -m mjx_quad.train --preset smoke --env rugged        # tiny CPU run
    python -m mjx_quad.train --run-dir runs/x --resume          # continue a stopped run
    python -m mjx_quad.train --run-dir unpacked_export --resume # ... or an exported one, elsewhere
    python -m mjx_quad.train --coordinator host0:1234 --num-processes 2 --process-id 0   # multi-host

Any config field can be overridden as section.field=value, e.g. `ppo.entropy_cost=0.01
env.depth.frames=8`; see mjx_quad/config.py for every field. Progress goes to the console, to
TensorBoard event files (<run-dir>/tb) and to <run-dir>/metrics.jsonl.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import functools
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from mjx_quad import distributed
from mjx_quad.config import PRESETS, SCENES, RunConfig, apply_overrides, to_dict, with_scene
from mjx_quad.models.config import BACKBONES
from mjx_quad.xla_flags import apply_default_xla_flags

_COMPILED: dict = {}  # RunConfig -> compiled training chunk (one process, several runs: tests)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m mjx_quad.train", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--env", default="thin", help=f"scene: {', '.join(SCENES)} (default thin)")
    p.add_argument("--model", default=None, help=f"backbone: {', '.join(BACKBONES)} (default ssd_mamba2)")
    p.add_argument("--frames", type=int, default=None, help="depth frames stacked (paper: 4; ablation 8, 16)")
    p.add_argument("--num-envs", type=int, default=None, help="parallel environments (default 2048)")
    p.add_argument("--total-steps", type=int, default=None, help="environment steps to train (default 24,576,000)")
    p.add_argument("--seed", type=int, default=None, help="random seed of the first run (default 0)")
    p.add_argument("--num-seeds", type=int, default=None, help="independent seeds trained in one program")
    p.add_argument("--run-dir", default=None, help="output directory (default runs/<env>_<model>_s<seed>)")
    p.add_argument("--resume", action="store_true", help="continue from the run directory's latest checkpoint (a whole one, or an unpacked "
                   "`python -m mjx_quad.checkpoint export` archive: the learner, with fresh environments)")
    p.add_argument("--overwrite", action="store_true", help="delete an existing run directory first")
    p.add_argument("--time-limit", type=float, default=None, metavar="SECONDS",
                   help="stop cleanly (final checkpoint) after this much training wall-clock")  # fmt: skip
    p.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                   help="train across processes with jax.distributed: process 0's address (the same in every "
                   "process), or 'auto' to read the cluster (SLURM, Open MPI); the run dir must be shared")
    p.add_argument("--num-processes", type=int, default=None, help="processes in the run (with --coordinator)")
    p.add_argument("--process-id", type=int, default=None, help="this process's index, 0..N-1 (with --coordinator)")
    p.add_argument("--preset", default="paper", help=f"base settings: {', '.join(PRESETS)} (default paper)")
    p.add_argument("overrides", nargs="*", metavar="section.field=value", help="config overrides")
    return p


def resolve_config(args: argparse.Namespace) -> RunConfig:
    """The run config from CLI arguments; raises ValueError with one clear line on bad input."""
    if args.preset not in PRESETS:
        raise ValueError(f"unknown preset {args.preset!r}; valid: {', '.join(PRESETS)}")
    config = PRESETS[args.preset](with_scene(RunConfig(), args.env))
    flags = []
    if args.model is not None:
        if args.model not in BACKBONES:
            raise ValueError(f"unknown model {args.model!r}; valid: {', '.join(BACKBONES)}")
        flags.append(f"model.backbone={args.model}")
    for value, field in ((args.frames, "env.depth.frames"), (args.num_envs, "ppo.num_envs"),
                         (args.total_steps, "ppo.total_env_steps"), (args.num_seeds, "train.num_seeds")):  # fmt: skip
        if value is not None:
            if value <= 0:
                raise ValueError(f"--{field.split('.')[-1].replace('_', '-')}={value} must be > 0")
            flags.append(f"{field}={value}")
    if args.seed is not None:
        flags.append(f"train.seed={args.seed}")
    if args.time_limit is not None and not args.time_limit > 0:  # `not >` also rejects nan
        raise ValueError(f"--time-limit={args.time_limit} must be > 0 seconds")
    config = apply_overrides(config, flags + list(args.overrides))
    if config.model.backbone == "proprio_only" and config.env.depth.enabled:
        # The blind baseline never looks: skip ray casting (observations keep their shape, zeros).
        config = apply_overrides(config, ["env.depth.enabled=False"])
    return config.validate()


def main(argv: list[str] | None = None) -> int:
    apply_default_xla_flags()
    args = build_parser().parse_intermixed_args(argv)  # key=value overrides may sit between options
    try:
        config = resolve_config(args)
        distributed.initialize(args.coordinator, args.num_processes, args.process_id)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    run_dir = Path(args.run_dir or f"runs/{config.env.scene_name}_{config.model.backbone}_s{config.train.seed}")

    from mjx_quad import checkpoint

    if args.resume and args.overwrite:
        print("error: --resume and --overwrite exclude each other", file=sys.stderr)
        return 2
    if run_dir.exists() and not run_dir.is_dir():
        print(f"error: --run-dir {run_dir} is a file, not a directory", file=sys.stderr)
        return 2
    if run_dir.exists() and not args.overwrite:
        saved_path = run_dir / checkpoint.CONFIG_FILE
        if not args.resume:
            if any(run_dir.iterdir()):
                print(f"error: run directory {run_dir} is not empty; pass --resume to continue it or --overwrite",
                      file=sys.stderr)  # fmt: skip
                return 2
        elif saved_path.is_file():
            try:
                saved = checkpoint.read_config(run_dir)
            except checkpoint.CheckpointError as e:
                print(f"error: {e}", file=sys.stderr)
                return 2
            diff = _config_diff(saved, config)
            if diff and (argv_has_settings(args)):
                print(f"error: run directory {run_dir} holds another run's config (differs in {', '.join(diff[:5])}); "
                      "resume without settings or use a new --run-dir", file=sys.stderr)  # fmt: skip
                return 2
            config = saved
        else:  # a resumable run always holds its config, written before anything else
            print(f"error: --resume: {run_dir} holds no mjx_quad run (no {checkpoint.CONFIG_FILE}); "
                  "name a run directory or an unpacked export", file=sys.stderr)  # fmt: skip
            return 2
    elif args.resume:
        print(f"error: --resume: run directory {run_dir} does not exist", file=sys.stderr)
        return 2
    distributed.barrier("run_dir_checked")  # every process checked it before any process changes it
    if args.overwrite and run_dir.exists() and distributed.is_primary():
        shutil.rmtree(run_dir)
    distributed.barrier("run_dir_cleared")
    return train(config, run_dir, resume=args.resume, time_limit=args.time_limit)


def argv_has_settings(args: argparse.Namespace) -> bool:
    return bool(args.overrides) or any(
        getattr(args, k) is not None for k in ("model", "frames", "num_envs", "total_steps", "seed", "num_seeds")
    ) or args.preset != "paper" or args.env != "thin"


def _config_diff(a, b, prefix: str = "") -> list[str]:
    out = []
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if dataclasses.is_dataclass(x):
            out += _config_diff(x, y, f"{prefix}{f.name}.")
        elif x != y:
            out.append(f"{prefix}{f.name}")
    return out


@functools.lru_cache(maxsize=4)
def _programs(config: RunConfig):
    """(init, chunk) jitted for `config`; cached so repeated runs in one process compile once."""
    from mjx_quad.envs import make_env
    from mjx_quad.models.policies import make_policy
    from mjx_quad.ppo.train_step import make_train_chunk

    env = make_env(config.env.scene_name, config.env)
    ac = make_policy(config.model, env.observation_shapes["proprio"][0], env.observation_shapes["depth"], env.action_size)
    return make_train_chunk(env, ac, config)


def init_and_compile(init, chunk, seed_keys):
    """(initial state, compiled chunk). The chunk is lowered from init's abstract output and
    compiled on a second thread while init compiles and runs: XLA releases the GIL while it
    compiles, so a cold start costs the longer of the two instead of their sum."""
    import jax

    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        future = pool.submit(lambda: chunk.lower(jax.eval_shape(init, seed_keys)).compile())
        state = init(seed_keys)
        return state, future.result()


def train(config: RunConfig, run_dir: Path, resume: bool = False, time_limit: float | None = None) -> int:
    import jax
    from tensorboardX import SummaryWriter

    from mjx_quad import checkpoint

    config = _dividing_iterations_per_call(config)
    ppo, tr = config.ppo, config.train
    init, chunk = _programs(config)
    seed_keys = jax.vmap(jax.random.PRNGKey)(np.arange(tr.seed, tr.seed + tr.num_seeds))

    # Several processes (jax.distributed) train one run: process 0 alone prints and writes the run's
    # files; every process takes part in the training program and in each checkpoint.
    primary = distributed.is_primary()
    say = print if primary else lambda *a, **k: None
    if primary:
        checkpoint.write_config(run_dir, config)
    distributed.barrier("config_written")  # no process writes checkpoint shards into a dir without its config
    mngr = checkpoint.manager(run_dir, keep=tr.keep_checkpoints)
    processes = f", {jax.process_count()} processes" if jax.process_count() > 1 else ""
    say(f"mjx_quad: {config.model.backbone} on {config.env.scene_name}, {ppo.num_envs} envs x {ppo.unroll_length} "
          f"steps = {ppo.samples_per_iteration:,} samples/iteration, {ppo.num_iterations} iterations "
          f"({ppo.num_iterations * ppo.samples_per_iteration:,} env steps), {tr.num_seeds} seed(s), "
          f"{jax.device_count()} x {jax.devices()[0].device_kind}{processes}, run dir {run_dir}", flush=True)  # fmt: skip

    t0 = time.perf_counter()
    if config in _COMPILED:
        state, compiled = init(seed_keys), _COMPILED[config]
    else:
        state, compiled = init_and_compile(init, chunk, seed_keys)
        _COMPILED[config] = compiled
    if resume and mngr.latest_step() is not None:
        state, step, whole = checkpoint.restore_state(run_dir, state, config)
        say(f"resumed from checkpoint at {step:,} env steps"
              + ("" if whole else " (learner only: parameters, optimiser, normaliser, RNG; environments reset)"), flush=True)  # fmt: skip
    compile_s = time.perf_counter() - t0
    say(f"compiled in {compile_s:.1f} s (init + training step)", flush=True)

    writer = SummaryWriter(str(run_dir / "tb")) if primary else None
    log_path = run_dir / "metrics.jsonl"
    iteration = start_iteration = int(np.asarray(state.iteration)[0])
    if primary:
        _truncate_log(log_path, start_iteration)
    per_call = tr.iterations_per_call
    train_s, last = 0.0, {}
    try:
        while iteration < ppo.num_iterations:
            t_call = time.perf_counter()
            state, metrics = compiled(state)
            metrics = jax.device_get(metrics)  # syncs; (per_call, seeds) per metric
            elapsed = time.perf_counter() - t_call
            train_s += elapsed
            iteration += per_call
            if float(np.max(metrics["nonfinite"])) > 0:  # metrics are global: every process stops here
                say(f"error: non-finite loss or parameters at iteration {iteration}; training stopped, the last "
                      f"good checkpoint in {run_dir / checkpoint.CHECKPOINT_SUBDIR} is intact", file=sys.stderr)  # fmt: skip
                return 3
            env_steps = iteration * ppo.samples_per_iteration
            sps = per_call * ppo.samples_per_iteration * tr.num_seeds / elapsed
            last = {k: np.asarray(v[-1]) for k, v in metrics.items()}
            if primary:
                with open(log_path, "a") as f:
                    for i in range(per_call):
                        row = {"iteration": iteration - per_call + i + 1,
                               "env_steps": (iteration - per_call + i + 1) * ppo.samples_per_iteration,
                               "env_steps_per_s": sps} | {k: np.asarray(v[i]).tolist() for k, v in metrics.items()}  # fmt: skip
                        f.write(json.dumps(row) + "\n")
                for k, v in last.items():
                    writer.add_scalar(k, float(np.mean(v)), env_steps)
                writer.add_scalar("perf/env_steps_per_s", sps, env_steps)
            if iteration % tr.log_every < per_call or iteration >= ppo.num_iterations:
                eta = (ppo.num_iterations - iteration) * train_s / max(1, iteration - start_iteration)
                say(_progress(iteration, ppo.num_iterations, env_steps, sps, last, train_s, eta), flush=True)
            if iteration % tr.checkpoint_every < per_call or iteration >= ppo.num_iterations:
                checkpoint.save(mngr, state, config)
            # Process 0's clock decides, so that every process stops after the same call.
            if time_limit is not None and distributed.agree(train_s >= time_limit):
                say(f"time limit of {time_limit:.0f} s reached at iteration {iteration}", flush=True)
                break
    finally:
        if writer is not None:
            writer.close()
    if mngr.latest_step() is None or mngr.latest_step() < int(np.asarray(state.env_steps)[0]):
        checkpoint.save(mngr, state, config)
    say(f"done: compile {compile_s:.1f} s, train {train_s:.1f} s, "
          f"{ppo.samples_per_iteration * (iteration - start_iteration) * tr.num_seeds / max(train_s, 1e-9):,.0f} env steps/s overall "
          f"(this call's steps); "
          f"checkpoint {run_dir / checkpoint.CHECKPOINT_SUBDIR}", flush=True)  # fmt: skip
    if not primary:
        return 0
    _final_table(last)
    # A resumed run's steps were trained over several calls: its rate is the whole log's.
    train_s_total = _logged_train_s(log_path, ppo.samples_per_iteration * tr.num_seeds)
    checkpoint.write_text_atomic(run_dir / "summary.json", json.dumps({
        "compile_s": compile_s, "train_s": train_s, "train_s_total": train_s_total,
        "env_steps_per_s": iteration * ppo.samples_per_iteration * tr.num_seeds / max(train_s_total, 1e-9),
        "iterations": iteration, "env_steps": iteration * ppo.samples_per_iteration,
        "final": {k: np.asarray(v).tolist() for k, v in last.items()}, "config": to_dict(config),
    }, indent=2))  # fmt: skip
    return 0


def _dividing_iterations_per_call(config: RunConfig) -> RunConfig:
    """`train.iterations_per_call` lowered to the largest count that divides the run's iterations,
    so the last call does not run past the budget (1,500 iterations at 16 per call would run 1,504)."""
    total, per_call = config.ppo.num_iterations, config.train.iterations_per_call
    fitted = max(d for d in range(1, min(per_call, total) + 1) if total % d == 0)
    if fitted == per_call:
        return config
    print(f"train.iterations_per_call={per_call} does not divide the run's {total} iterations; using {fitted}", flush=True)
    return dataclasses.replace(config, train=dataclasses.replace(config.train, iterations_per_call=fitted))


def _logged_train_s(log_path: Path, samples_per_row: int) -> float:
    """Training seconds of every iteration in the log, over all calls: each row holds its call's
    rate, so a row took samples_per_row / rate seconds (samples_per_row = samples per iteration x
    seeds). Iterations a crash lost, and re-ran after a resume, count once (the log holds them once)."""
    rows = (json.loads(line) for line in log_path.read_text().splitlines())
    return sum(samples_per_row / row["env_steps_per_s"] for row in rows)


def _truncate_log(log_path: Path, iteration: int) -> None:
    """Drops log rows after `iteration`: a resumed run re-runs the iterations its checkpoint had
    not reached, and would otherwise log them twice. Rewritten atomically."""
    if not log_path.is_file():
        return
    lines = log_path.read_text().splitlines(keepends=True)
    kept = [line for line in lines if json.loads(line)["iteration"] <= iteration]
    if len(kept) < len(lines):
        from mjx_quad.checkpoint import write_text_atomic

        write_text_atomic(log_path, "".join(kept))


def _progress(it, total, env_steps, sps, m, train_s, eta) -> str:
    def mean(k):
        return float(np.mean(m[k])) if k in m else float("nan")

    return (f"it {it:>5}/{total} | {env_steps:>12,} steps ({100 * it / total:5.1f}%) | {sps:>9,.0f} steps/s | "
            f"return {mean('episode/return'):8.2f} | dist {mean('episode/distance'):6.2f} m | "
            f"coll {mean('episode/collisions'):6.1f} | eps {mean('episodes'):6.0f} | density {mean('density'):.2f} | "
            f"ETA {_hms(eta)}")  # fmt: skip


def _hms(seconds: float) -> str:
    seconds = int(max(0, seconds))
    return f"{seconds // 3600}h{seconds // 60 % 60:02d}m{seconds % 60:02d}s" if seconds >= 3600 else \
        f"{seconds // 60}m{seconds % 60:02d}s"  # fmt: skip


def _final_table(last: dict) -> None:
    if not last:
        return
    print("\nfinal iteration (mean +/- std over seeds):")
    for k in ("episode/return", "episode/distance", "episode/collisions", "episode/spheres", "episode/fell",
              "episode/length", "loss/entropy", "loss/approx_kl"):  # fmt: skip
        if k in last:
            v = np.asarray(last[k], float)
            print(f"  {k:<22} {v.mean():10.3f} +/- {v.std():.3f}")


if __name__ == "__main__":
    sys.exit(main())
