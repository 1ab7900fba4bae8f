"""Model complexity table (the paper's "Model complexity and resource usage") and a token-scaling sweep.

    python -m mjx_quad.complexity [--quick] [--json PATH]

Per backbone at the paper's input sizes: actor parameters (and actor + critic), fp32 size, FLOPs of
one single-observation actor forward (XLA cost analysis) and the compiled memory of one PPO-like
value_and_grad step at minibatch 1024 (temp + argument + output bytes), next to the paper's
numbers. The paper's parameter counts come from the reference code's sizes (token width 64, 84-D
proprio, 6-D action); the "@ref" column counts our networks at those sizes.

The sweep times one Mamba2 layer (scan and chunked SSD) against one softmax-attention transformer
layer at width 128 over growing token counts: medians of jitted runs after warm-up.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp

from mjx_quad.cli import output_file_problem, positive_int, positive_ints
from mjx_quad.models import BACKBONES, ActorCritic, Mamba2, ModelConfig, TransformerLayer, make_policy

PAPER_SIZES = dict(proprio_size=93, depth_shape=(4, 64, 64), action_size=12)
REFERENCE_CODE_SIZES = dict(token_width=64, head_dim=16, proprio_size=84, action_size=6)
# Paper Table "Model complexity and resource usage" (RTX 3090, PyTorch).
PAPER_TABLE = {
    "ssd_mamba2": dict(params=342_940, size_mb=1.31, mflops=11.01, allocated_mb=411.39, reserved_mb=444.00),
    "transformer": dict(params=386_476, size_mb=1.47, mflops=11.05, allocated_mb=167.56, reserved_mb=188.00),
    "transformer_vision": dict(
        params=266_092, size_mb=1.02, mflops=10.60, allocated_mb=139.57, reserved_mb=150.00
    ),
    "mamba2_vision": dict(
        params=222_556, size_mb=0.85, mflops=10.57, allocated_mb=406.36, reserved_mb=426.00
    ),
    "proprio_only": dict(params=220_684, size_mb=0.84, mflops=0.18, allocated_mb=14.16, reserved_mb=28.00),
}
MB = 2**20


def count_params(tree: Any) -> int:
    """Number of scalars in a pytree of arrays or ShapeDtypeStructs."""
    return sum(int(x.size) for x in jax.tree.leaves(tree))


def compile_all(programs: Sequence[tuple[Callable, tuple]]) -> list:
    """Compiled executables of fn(*args) for each (fn, args); args may be ShapeDtypeStructs, so
    nothing needs to be initialised or run to read costs."""
    return [jax.jit(fn).lower(*args).compile() for fn, args in programs]


def flops_of(compiled) -> float:
    """FLOPs from XLA's cost analysis of a compiled program."""
    cost = compiled.cost_analysis()
    if isinstance(cost, (list, tuple)):  # older jax returns one dict per device
        cost = cost[0]
    return float(cost["flops"])


def memory_bytes_of(compiled) -> int:
    """Device memory from XLA's memory analysis of a compiled program: temp + argument + output."""
    stats = compiled.memory_analysis()
    return int(stats.temp_size_in_bytes + stats.argument_size_in_bytes + stats.output_size_in_bytes)


def obs_spec(batch: int, proprio_size: int, depth_shape: tuple[int, int, int]) -> dict:
    """Shapes of a (batch, ...) observation dict, for compiling without data."""
    return {
        "proprio": jax.ShapeDtypeStruct((batch, proprio_size), jnp.float32),
        "depth": jax.ShapeDtypeStruct((batch, *depth_shape), jnp.float32),
    }


def actor_forward(ac: ActorCritic, params: Any, proprio_size: int, depth_shape: tuple[int, int, int]):
    """(fn, args) of one single-observation actor forward, for FLOPs."""
    return ac.policy_apply, ({"policy": params["policy"]}, obs_spec(1, proprio_size, depth_shape))


def train_step(
    ac: ActorCritic,
    params: Any,
    proprio_size: int,
    depth_shape: tuple[int, int, int],
    action_size: int,
    minibatch: int,
):
    """(fn, args) of value_and_grad of a PPO-shaped loss over actor and critic at `minibatch`."""

    def train_loss(params, obs, actions, returns):
        # PPO's shape of work: Gaussian log-likelihood of actions and a value regression.
        mean, log_std = ac.policy_apply(params, obs)
        log_prob = -0.5 * jnp.sum(((actions - mean) / jnp.exp(log_std)) ** 2 + 2 * log_std, axis=-1)
        return -jnp.mean(log_prob) + jnp.mean((ac.value_apply(params, obs) - returns) ** 2)

    args = (
        params,
        obs_spec(minibatch, proprio_size, depth_shape),
        jax.ShapeDtypeStruct((minibatch, action_size), jnp.float32),
        jax.ShapeDtypeStruct((minibatch,), jnp.float32),
    )
    return jax.value_and_grad(train_loss), args


def model_table(config: ModelConfig, minibatch: int = 1024) -> list[dict]:
    """One row per backbone: ours at the paper's input sizes (actor and actor + critic params, fp32
    MB, actor MFLOPs, train-step MB), ours at the reference code's sizes, the paper's numbers.
    Nothing is run or initialised, only compiled."""
    ref_sizes = dict(
        proprio_size=REFERENCE_CODE_SIZES["proprio_size"],
        depth_shape=PAPER_SIZES["depth_shape"],
        action_size=REFERENCE_CODE_SIZES["action_size"],
    )
    rows, programs = [], []
    for backbone in BACKBONES:
        ac = make_policy(dataclasses.replace(config, backbone=backbone), **PAPER_SIZES)
        params = jax.eval_shape(ac.init, jax.random.key(0))
        ref_config = dataclasses.replace(
            config,
            backbone=backbone,
            token_width=REFERENCE_CODE_SIZES["token_width"],
            head_dim=REFERENCE_CODE_SIZES["head_dim"],
        )
        ref_ac = make_policy(ref_config, **ref_sizes)
        ref_params = jax.eval_shape(ref_ac.init, jax.random.key(0))
        programs += [
            actor_forward(ac, params, PAPER_SIZES["proprio_size"], PAPER_SIZES["depth_shape"]),
            train_step(ac, params, **PAPER_SIZES, minibatch=minibatch),
            actor_forward(ref_ac, ref_params, ref_sizes["proprio_size"], ref_sizes["depth_shape"]),
        ]
        actor_params = count_params(params["policy"])
        rows.append(
            dict(
                backbone=backbone,
                actor_params=actor_params,
                actor_critic_params=count_params(params),
                size_mb=actor_params * 4 / MB,
                minibatch=minibatch,
                reference_sizes=dict(actor_params=count_params(ref_params["policy"])),
                paper=PAPER_TABLE[backbone],
            )
        )
    compiled = compile_all(programs)
    for index, row in enumerate(rows):
        forward, train, ref_forward = compiled[3 * index : 3 * index + 3]
        row["mflops"] = flops_of(forward) / 1e6
        row["train_step_mb"] = memory_bytes_of(train) / MB
        row["reference_sizes"]["mflops"] = flops_of(ref_forward) / 1e6
    return rows


def _median_seconds(fn: Callable, args: tuple, repeats: int) -> float:
    jax.block_until_ready(fn(*args))  # compile and warm up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def _device_memory_limit() -> int:
    """Bytes a program may use on the default device: the allocator's limit on accelerators, half
    the host's RAM on CPU (which reports none)."""
    stats = jax.devices()[0].memory_stats() or {}
    if "bytes_limit" in stats:
        return int(stats["bytes_limit"])
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2


def scaling_sweep(
    token_counts: Sequence[int],
    batch: int,
    repeats: int,
    config: ModelConfig,
    width: int = 128,
    with_forward: bool = True,
) -> list[dict]:
    """Time and compiled memory of one fusion layer vs token count, input (batch, tokens, width).

    Rows: layer in {mamba2_chunked, mamba2_scan, attention}, tokens, batch, width, forward_ms (None
    when with_forward is False), train_ms (forward + backward w.r.t. params and input; None when
    the program would not fit the device), train_mb (compiled memory of that step, always).
    """
    layers = {
        "mamba2_chunked": Mamba2(
            width, config.d_state, config.expand, config.head_dim, config.d_conv, config.chunk_size, "chunked"
        ),
        "mamba2_scan": Mamba2(
            width, config.d_state, config.expand, config.head_dim, config.d_conv, config.chunk_size, "scan"
        ),
        "attention": TransformerLayer(config.num_heads, config.mlp_dim),
    }
    memory_limit = _device_memory_limit()
    cases, programs = [], []
    for name, layer in layers.items():
        # Parameter shapes do not depend on the token count: initialise once.
        params = jax.jit(layer.init)(jax.random.key(0), jnp.zeros((1, 8, width)))

        def loss(params, x, layer=layer):
            return jnp.mean(layer.apply(params, x) ** 2)

        for tokens in token_counts:
            x = jax.random.normal(jax.random.key(tokens), (batch, tokens, width))
            cases.append((name, tokens, params, x))
            programs.append((jax.value_and_grad(loss, argnums=(0, 1)), (params, x)))
            if with_forward:
                programs.append((layer.apply, (params, x)))
    compiled = iter(compile_all(programs))
    rows = []
    for name, tokens, params, x in cases:
        # One compiled program serves both the timing and the memory analysis.
        train = next(compiled)
        forward = next(compiled) if with_forward else None
        train_bytes = memory_bytes_of(train)
        fits = train_bytes < memory_limit
        rows.append(
            dict(
                layer=name,
                tokens=tokens,
                batch=batch,
                width=width,
                forward_ms=1e3 * _median_seconds(forward, (params, x), repeats) if forward and fits else None,
                train_ms=1e3 * _median_seconds(train, (params, x), repeats) if fits else None,
                train_mb=train_bytes / MB,
            )
        )
    return rows


def run(
    quick: bool = False,
    config: ModelConfig | None = None,
    token_counts: Sequence[int] | None = None,
    batch: int | None = None,
) -> dict:
    """Both tables as plain data. quick: sweep batch 2 over 17, 65, 257 tokens, backward only, for
    CPU checks; otherwise batch 64 over 17 ... 4097 tokens. token_counts and batch override."""
    config = (config or ModelConfig()).validate()
    if quick:
        sweep = dict(token_counts=(17, 65, 257), batch=2, repeats=3, with_forward=False)
    else:
        sweep = dict(token_counts=(17, 65, 257, 1025, 4097), batch=64, repeats=10, with_forward=True)
    if token_counts is not None:
        sweep["token_counts"] = tuple(token_counts)
    if batch is not None:
        sweep["batch"] = batch
    if not sweep["token_counts"] or any(t < 1 for t in sweep["token_counts"]) or sweep["batch"] < 1:
        raise ValueError(
            f"token counts and batch must be positive; got {sweep['token_counts']}, {sweep['batch']}"
        )
    return dict(
        quick=quick,
        config=dataclasses.asdict(config),
        sizes=dict(PAPER_SIZES),
        reference_code_sizes=dict(REFERENCE_CODE_SIZES),
        models=model_table(config),
        scaling=scaling_sweep(config=config, **sweep),
        device=str(jax.devices()[0]),
    )


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    cells = [list(map(str, header))] + [[str(c) for c in row] for row in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(header))]
    lines = [
        "  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(row, widths, strict=True)))
        for row in cells
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def format_report(result: dict) -> str:
    """Aligned text tables of `run`'s result."""
    s = result["sizes"]
    ref = result["reference_code_sizes"]
    model_rows = [
        (
            r["backbone"],
            f"{r['actor_params']:,}",
            f"{r['actor_critic_params']:,}",
            f"{r['size_mb']:.2f}",
            f"{r['mflops']:.2f}",
            f"{r['train_step_mb']:.1f}",
            f"{r['reference_sizes']['actor_params']:,}",
            f"{r['reference_sizes']['mflops']:.2f}",
            f"{r['paper']['params']:,}",
            f"{r['paper']['size_mb']:.2f}",
            f"{r['paper']['mflops']:.2f}",
            f"{r['paper']['allocated_mb']:.1f}",
        )
        for r in result["models"]
    ]
    models = _table(
        (
            "backbone",
            "actor params",
            "actor+critic",
            "MB",
            "MFLOPs",
            f"train MB (mb {result['models'][0]['minibatch']})",
            "params@ref",
            "MFLOPs@ref",
            "paper params",
            "paper MB",
            "paper MFLOPs",
            "paper alloc MB",
        ),
        model_rows,
    )
    fmt = lambda v: "-" if v is None else f"{v:.3f}"
    scaling = _table(
        ("layer", "tokens", "batch", "fwd ms", "fwd+bwd ms", "fwd+bwd MB"),
        [
            (
                r["layer"],
                r["tokens"],
                r["batch"],
                fmt(r["forward_ms"]),
                fmt(r["train_ms"]),
                f"{r['train_mb']:.1f}",
            )
            for r in sorted(result["scaling"], key=lambda r: (r["tokens"], r["layer"]))
        ],
    )
    return (
        f"Model complexity at proprio {s['proprio_size']}, depth {'x'.join(map(str, s['depth_shape']))}, "
        f"action {s['action_size']}, token width {result['config']['token_width']} ({result['device']})\n"
        f"@ref: ours at the reference code's sizes (width {ref['token_width']}, Mamba2 head_dim "
        f"{ref['head_dim']}, proprio {ref['proprio_size']}, action {ref['action_size']}), where the "
        f"paper's parameter counts come from. FLOPs: XLA cost analysis of one observation.\n"
        f"{models}\n\nOne fusion layer vs token count (width {result['scaling'][0]['width']})\n{scaling}\n"
    )


def main(argv: Sequence[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m mjx_quad.complexity", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny sweep, for a CPU (about a minute and a half on 2 cores)")
    parser.add_argument("--json", metavar="PATH", help="also write the result as JSON")
    parser.add_argument("--tokens", type=positive_ints, help="sweep token counts, e.g. 17,65,257,1025")
    parser.add_argument("--batch", type=positive_int, help="sweep batch size")
    args = parser.parse_args(argv)
    if problem := output_file_problem("--json", args.json):
        parser.error(problem)
    result = run(quick=args.quick, token_counts=args.tokens, batch=args.batch)
    print(format_report(result))
    if args.json:
        from mjx_quad.checkpoint import write_text_atomic

        write_text_atomic(args.json, json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
