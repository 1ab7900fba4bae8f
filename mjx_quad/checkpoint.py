"""Orbax checkpoints of training runs, and `load_policy` for evaluation and deployment.

A run directory holds `config.json` (the resolved RunConfig) and `checkpoints/<step>/`, each with
  state    the whole TrainState (parameters, optimiser, normaliser, environments, RNG, step counts),
           so `--resume` continues where the run stopped;
  learner  the rest of the state but the environments and the parameters (those are in policy):
           what `export` keeps beside policy, so `--resume` on an unpacked export continues the
           optimisation on another machine, with freshly reset environments;
  policy   parameters and observation statistics alone, what inference needs (in an actor-only
           export, `export --actor-only`, the actor's parameters without the value network's);
  meta     format tag, backbone, env, step (and "critic": False in an actor-only export): how a
           foreign or mismatched checkpoint is recognised.
Orbax writes each step into a temporary directory and renames it when complete, so a run killed
mid-write leaves the previous checkpoint as the latest one.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

from mjx_quad.config import RunConfig, from_dict, to_dict

FORMAT = "mjx_quad/1"
CHECKPOINT_SUBDIR = "checkpoints"
CONFIG_FILE = "config.json"


class CheckpointError(ValueError):
    """A missing, unreadable, foreign or mismatched checkpoint."""


def write_text_atomic(path: str | Path, text: str) -> None:
    """Writes `path` through a temporary file beside it and a rename: readers and a crash mid-write
    see the old file or the whole new one, never part of it."""
    path = Path(path)
    tmp = path.with_name(path.name + ".partial")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_config(run_dir: Path, config: RunConfig) -> None:
    """Writes config.json atomically."""
    run_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(run_dir / CONFIG_FILE, json.dumps(to_dict(config), indent=2, sort_keys=True))


def read_config(run_dir: Path) -> RunConfig:
    path = Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        raise CheckpointError(f"no {CONFIG_FILE} in {run_dir}: not an mjx_quad run directory")
    try:
        return from_dict(RunConfig, json.loads(path.read_text()))
    except (ValueError, TypeError, KeyError) as e:
        raise CheckpointError(f"{path} is not a valid mjx_quad config: {e}") from None


def manager(run_dir: Path, keep: int = 3) -> ocp.CheckpointManager:
    options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True, enable_async_checkpointing=False)
    return ocp.CheckpointManager(Path(run_dir).absolute() / CHECKPOINT_SUBDIR, options=options)


def policy_payload(state) -> dict:
    """What inference needs, as plain arrays: parameters and the proprio normaliser (seed axis kept)."""
    return {"params": state.params, "obs_mean": state.normalizer.mean, "obs_std": state.normalizer.std}


def learner_payload(state):
    """The TrainState without its environments (and recurrent per-environment carry), and without
    the parameters, which the policy item already holds: an export stays ~3x the policy's size."""
    return state._replace(params=None, env_state=None, agent=None)


def _strip_empty(tree):
    """Orbax cannot store zero-size arrays (MJX data has a few, e.g. `act` for a model without
    activations): they become None in the checkpoint and come back from the live state on restore."""
    return jax.tree.map(lambda x: None if np.prod(x.shape) == 0 else x, tree)


def _refill_empty(template, restored):
    return jax.tree.map(lambda t, r: t if r is None else r, template, restored, is_leaf=lambda x: x is None)


def save(mngr: ocp.CheckpointManager, state, config: RunConfig) -> int:
    step = int(np.asarray(state.env_steps).reshape(-1)[0])
    meta = {"format": FORMAT, "backbone": config.model.backbone, "env": config.env.scene_name, "env_steps": step,
            "num_seeds": config.train.num_seeds}  # fmt: skip
    mngr.save(
        step,
        args=ocp.args.Composite(
            state=ocp.args.StandardSave(_strip_empty(state)), learner=ocp.args.StandardSave(learner_payload(state)),
            policy=ocp.args.StandardSave(policy_payload(state)),
            meta=ocp.args.JsonSave(meta), config=ocp.args.JsonSave(to_dict(config)),
        ),  # fmt: skip
        force=True,
    )
    mngr.wait_until_finished()
    return step


def _checkpoint_root(path: Path) -> tuple[Path, int | None]:
    """A run dir, its checkpoints/ dir, or one step's dir -> (checkpoints dir, step or None)."""
    path = Path(path).absolute()
    if not path.exists():
        raise CheckpointError(f"checkpoint path {path} does not exist")
    if not path.is_dir():
        hint = f"; unpack an export first (tar -xzf {path.name} -C DIR) and pass DIR" if path.name.endswith(".tar.gz") else ""
        raise CheckpointError(f"checkpoint path {path} is a file, not a run directory or checkpoint step{hint}")
    if (path / CHECKPOINT_SUBDIR).is_dir():
        return path / CHECKPOINT_SUBDIR, None
    if path.name.isdigit() and (path / "meta").exists():
        return path.parent, int(path.name)
    if any(p.name.isdigit() for p in path.iterdir()):
        return path, None
    raise CheckpointError(f"no mjx_quad checkpoint under {path} (expected a run directory or a checkpoint step)")


def _open(path: Path) -> tuple[ocp.CheckpointManager, int, dict]:
    root, step = _checkpoint_root(path)
    mngr = ocp.CheckpointManager(root, options=ocp.CheckpointManagerOptions(create=False))
    step = mngr.latest_step() if step is None else step
    if step is None:
        raise CheckpointError(f"no complete checkpoint in {root}")
    try:
        meta = mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
    except Exception as e:  # orbax raises many types for a damaged directory
        raise CheckpointError(f"checkpoint {root / str(step)} is unreadable ({type(e).__name__}: {e})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint {root / str(step)} is not an mjx_quad checkpoint (format {meta!r})")
    return mngr, step, meta


def restore_state(run_dir: Path, live_state, config: RunConfig):
    """(TrainState, step, whole) from the latest checkpoint of `run_dir`, checked against the run's
    `config`; `live_state` is a freshly initialised state of the same run (its structure, shapes,
    zero-size leaves and device placement). whole is False when the checkpoint holds only the
    learner (an unpacked export): the environments are then live_state's fresh ones."""
    mngr, step, meta = _open(run_dir)
    if meta["backbone"] != config.model.backbone or meta["env"] != config.env.scene_name:
        raise CheckpointError(
            f"checkpoint {run_dir} is of model {meta['backbone']!r} on env {meta['env']!r}, "
            f"not {config.model.backbone!r} on {config.env.scene_name!r}"
        )
    items = {p.name for p in (Path(mngr.directory) / str(step)).iterdir()}
    whole = "state" in items
    if not whole and "learner" not in items:
        raise CheckpointError(f"checkpoint {run_dir} step {step} holds a policy only (an export from before "
                              f"learner items existed): it can be evaluated, not resumed")  # fmt: skip
    try:
        if whole:
            abstract = _strip_empty(jax.tree.map(ocp.utils.to_shape_dtype_struct, live_state))
            restored = mngr.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract)))
            return _refill_empty(live_state, restored["state"]), step, True
        abstract = {name: jax.tree.map(ocp.utils.to_shape_dtype_struct, payload(live_state))
                    for name, payload in (("learner", learner_payload), ("policy", policy_payload))}  # fmt: skip
        restored = mngr.restore(step, args=ocp.args.Composite(**{k: ocp.args.StandardRestore(v) for k, v in abstract.items()}))
    except Exception as e:
        raise CheckpointError(f"checkpoint {run_dir} step {step} does not fit this run ({type(e).__name__}: {e})") from None
    learner = restored["learner"]._replace(params=restored["policy"]["params"])
    return learner._replace(env_state=live_state.env_state, agent=live_state.agent), step, False


class LoadedPolicy(NamedTuple):
    # jitted (obs batch) -> (B, 12) actions in [-1, 1]: the Gaussian mean, or a sample if stochastic.
    # Temporal (recurrent) policies: act(obs, carry, start) -> (actions, carry), with
    # carry = initial_carry(B) at the start and start (B,) True on an episode's first step.
    act: Any
    config: RunConfig
    step: int
    params: Any  # the selected seed's parameters
    normalizer: dict  # {"mean": (93,), "std": (93,)}
    actor_critic: Any
    initial_carry: Any = None  # temporal policies: batch -> recurrent state; None otherwise


def _restore_policy_item(mngr: ocp.CheckpointManager, step: int, meta: dict, path) -> tuple[dict, RunConfig, Any, dict]:
    """(the raw config item, its RunConfig, the actor-critic, the policy item with its seed axis:
    {"params", "obs_mean", "obs_std"}) of checkpoint `step`, opened by `_open(path)`. An actor-only
    export (meta "critic": False) holds params["policy"] alone."""
    from mjx_quad.envs.robot import PROPRIO_SIZE
    from mjx_quad.models.policies import make_policy

    try:
        raw_config = mngr.restore(step, args=ocp.args.Composite(config=ocp.args.JsonRestore()))["config"]
        config = from_dict(RunConfig, raw_config)
    except Exception as e:
        raise CheckpointError(f"checkpoint {path} step {step} has no readable config ({type(e).__name__}: {e})") from None
    num_seeds = meta.get("num_seeds", 1)
    ac = make_policy(config.model, PROPRIO_SIZE, config.env.depth.shape, 12)
    # Restore onto this process's default device: a checkpoint written on a GPU (or several) then
    # loads on a laptop's CPU, whose device topology orbax would otherwise refuse as a mismatch.
    device = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
    seeded = lambda x: jax.ShapeDtypeStruct((num_seeds, *x.shape), x.dtype, sharding=device)  # noqa: E731
    stats = jax.ShapeDtypeStruct((PROPRIO_SIZE,), jnp.float32)
    params = jax.eval_shape(ac.init, jax.random.PRNGKey(0))
    if not meta.get("critic", True):
        params = {"policy": params["policy"]}
    template = {"params": jax.tree.map(seeded, params), "obs_mean": seeded(stats), "obs_std": seeded(stats)}
    try:
        restored = mngr.restore(step, args=ocp.args.Composite(policy=ocp.args.StandardRestore(template)))
    except Exception as e:
        raise CheckpointError(
            f"checkpoint {path} step {step}: its policy does not match model {config.model.backbone!r} "
            f"({type(e).__name__}: {str(e)[:200]})"
        ) from None
    return raw_config, config, ac, restored["policy"]


def load_policy(path: str | Path, seed_index: int = 0, deterministic: bool = True) -> LoadedPolicy:
    """A jitted inference function from a run directory or a checkpoint step directory.

    `act(obs)` takes {"proprio": (B, 93) raw, "depth": (B, F, H, W)} (plus an rng key as second
    argument when deterministic=False) and returns actions (B, 12) clipped to [-1, 1].
    """
    mngr, step, meta = _open(Path(path))
    num_seeds = meta.get("num_seeds", 1)
    if not 0 <= seed_index < num_seeds:
        raise CheckpointError(f"seed_index={seed_index} out of range; checkpoint holds {num_seeds} seed(s)")
    _, config, ac, policy_item = _restore_policy_item(mngr, step, meta, path)
    payload = jax.tree.map(lambda x: jnp.asarray(x)[seed_index], policy_item)
    params = payload["params"]
    normalizer = {"mean": payload["obs_mean"], "std": payload["obs_std"]}
    clip = config.ppo.obs_clip if config.ppo.normalize_observations else None

    def normalize(obs):
        proprio = (obs["proprio"] - normalizer["mean"]) / normalizer["std"]
        if clip is not None:
            proprio = jnp.clip(proprio, -clip, clip)
        return {"proprio": proprio, "depth": obs["depth"]}

    def finish(mean, log_std, rng):
        if rng is not None:
            mean = mean + jnp.exp(log_std) * jax.random.normal(rng, mean.shape)
        return jnp.clip(mean, -1.0, 1.0)

    if ac.initial_carry is not None:

        def act(obs, carry, start, rng=None):
            seq = jax.tree.map(lambda x: x[:, None], normalize(obs))
            mean, log_std, carry = ac.policy_sequence(params, seq, carry, jnp.asarray(start)[:, None])
            return finish(mean[:, 0], log_std, None if deterministic else rng), carry

        initial = lambda batch: ac.initial_carry(batch)["policy"]  # noqa: E731
    else:

        def act(obs, rng=None):
            mean, log_std = ac.policy_apply(params, normalize(obs))
            return finish(mean, log_std, None if deterministic else rng)

        initial = None
    return LoadedPolicy(jax.jit(act), config, step, params, normalizer, ac, initial)


RUN_FILES = (CONFIG_FILE, "metrics.jsonl", "summary.json")


def export_policy(path: str | Path, out: str | Path, learner: bool = True, critic: bool = True) -> Path:
    """Writes `out` (.tar.gz): a run directory holding `path`'s latest (or given) checkpoint step
    without its environments - the policy, learner, meta and config items - plus the run's config,
    metrics and summary. A few MB instead of the whole training state (~0.5 GB at 2,048 envs).
    Unpacked, it serves `load_policy` and `evaluate`, and `train --resume` continues the run from it
    with fresh environments. learner=False leaves out the learner item (the optimiser state, about
    twice the policy): the archive then serves evaluation only. critic=False (with learner=False)
    also drops the value network, which acting never uses: for two-network backbones the archive
    halves again. Written to a temporary file, then renamed."""
    import shutil
    import tarfile
    import tempfile

    out = Path(out)
    if not out.name.endswith(".tar.gz"):
        raise CheckpointError(f"export target {str(out)!r} must end in .tar.gz")
    if not out.parent.is_dir():
        raise CheckpointError(f"export target directory {str(out.parent)!r} does not exist")
    if learner and not critic:
        raise CheckpointError("an export without the critic cannot keep the learner (its optimiser state is the critic's too)")
    mngr, step, meta = _open(Path(path))
    step_dir = Path(mngr.directory) / str(step)
    run_dir = Path(mngr.directory).parent
    tmp = out.with_name(out.name + ".partial")
    actor_dir = None
    try:
        if not critic:  # a fresh step holding the actor's parameters, the normaliser, meta and config
            raw_config, _, _, policy_item = _restore_policy_item(mngr, step, meta, path)
            actor_dir = Path(tempfile.mkdtemp(prefix=out.name + ".", dir=out.parent))
            actor = manager(actor_dir)
            actor.save(step, args=ocp.args.Composite(
                policy=ocp.args.StandardSave({**policy_item, "params": {"policy": policy_item["params"]["policy"]}}),
                meta=ocp.args.JsonSave({**meta, "critic": False}), config=ocp.args.JsonSave(raw_config),
            ))  # fmt: skip
            actor.wait_until_finished()
            step_dir = actor_dir / CHECKPOINT_SUBDIR / str(step)
        with tarfile.open(tmp, "w:gz") as tar:
            for name in RUN_FILES:
                if (run_dir / name).is_file():
                    tar.add(run_dir / name, arcname=name)
            for item in sorted(step_dir.iterdir()):
                if item.name != "state" and (learner or item.name != "learner"):
                    tar.add(item, arcname=f"{CHECKPOINT_SUBDIR}/{step}/{item.name}")
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
        if actor_dir is not None:
            shutil.rmtree(actor_dir, ignore_errors=True)
    return out


def main(argv: list[str] | None = None) -> int:
    """`python -m mjx_quad.checkpoint export [--policy-only | --actor-only] RUN_DIR OUT.tar.gz`: a run
    without its environments (with --policy-only, without its optimiser state: for evaluation only;
    with --actor-only, without the value network too: the smallest archive that acts)."""
    import argparse
    import sys

    p = argparse.ArgumentParser(prog="python -m mjx_quad.checkpoint", description=main.__doc__)
    p.add_argument("command", choices=("export",))
    p.add_argument("checkpoint", help="run directory or checkpoint step directory")
    p.add_argument("out", help="archive to write (.tar.gz); unpack it and pass the folder to evaluate")
    keep = p.add_mutually_exclusive_group()
    keep.add_argument("--policy-only", action="store_true", help="leave out the learner item: evaluable, not resumable")
    keep.add_argument("--actor-only", action="store_true",
                      help="leave out the learner and the value network: evaluable, not resumable, smallest")  # fmt: skip
    args = p.parse_args(argv)
    try:
        out = export_policy(args.checkpoint, args.out, learner=not (args.policy_only or args.actor_only),
                            critic=not args.actor_only)  # fmt: skip
    except CheckpointError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"exported {out} ({out.stat().st_size / 2**20:.1f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
