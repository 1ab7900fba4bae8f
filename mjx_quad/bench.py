"""`python -m mjx_quad.bench {env,depth,model,train,latency,all}`: the speed of every part.

One JSON line per measurement (name, device, batch, figure, unit, compile time, paired baseline),
then a table. Real figures come from a GPU; `--quick` runs tiny sizes on the CPU (a test keeps it
working).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from mjx_quad.cli import names, output_file_problem, positive_int, positive_ints
from mjx_quad.xla_flags import apply_default_xla_flags

SUITES = ("env", "depth", "model", "train", "latency", "all", "report")
SCENES = ("thin", "rugged", "sphere", "flat", "moving")
BACKBONES = ("ssd_mamba2", "transformer", "transformer_vision", "mamba2_vision", "proprio_only")


def main(argv: list[str] | None = None) -> int:
    apply_default_xla_flags()
    p = argparse.ArgumentParser(prog="python -m mjx_quad.bench", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("suite", choices=SUITES)
    p.add_argument("--quick", action="store_true", help="tiny sizes (CPU smoke check of the suite)")
    p.add_argument("--envs", type=positive_ints, default=None, help="batch sizes, e.g. 1024,4096,8192")
    p.add_argument("--scenes", type=names(SCENES), default=None, help="comma-separated scenes")
    p.add_argument("--backbones", type=names(BACKBONES), default=None, help="comma-separated backbones")
    p.add_argument("--steps", type=positive_int, default=20, help="env steps per timed program (env suite)")
    p.add_argument("--no-baseline", action="store_true", help="skip vmap(mjx.ray) in the depth suite")
    p.add_argument("--no-breakdown", action="store_true", help="train suite: skip the time breakdown")
    p.add_argument("--out", default=None, help="also append the JSON lines to this file")
    p.add_argument("overrides", nargs="*",
                   help="config overrides section.field=value applied to every run; for report, the JSON-lines files")  # fmt: skip
    p.add_argument("--md", default=None, help="report: write the Markdown table to this file")
    args = p.parse_intermixed_args(argv)  # key=value overrides may follow options
    for flag, path in (("--out", args.out), ("--md", args.md)):
        if problem := output_file_problem(flag, path):
            p.error(problem)
    if args.suite == "report":
        # `bench report FILE.jsonl ... [--md OUT]`: the targets next to saved measurements.
        from mjx_quad import perf

        paths = args.overrides
        missing = [x for x in paths if not os.path.isfile(x)]
        if not paths or missing:
            p.error(f"report needs JSON-lines files written by --out; not found: {missing or '(none given)'}")
        try:
            table = perf.report(paths)
        except ValueError as err:
            p.error(str(err))
        print(table, end="")
        if args.md:
            from mjx_quad.checkpoint import write_text_atomic

            regenerate = f"python -m mjx_quad.bench report {' '.join(paths)} --md {args.md}"
            write_text_atomic(args.md, f"# Benchmark results\n\nRegenerate: `{regenerate}`\n\n{table}")
        return 0

    from mjx_quad import perf

    try:  # a bad override fails now, in one line, not after minutes of other measurements
        perf.run_config("thin", list(args.overrides)).validate()
    except ValueError as err:
        p.error(str(err))
    quick = args.quick
    small = ["env.depth.height=16", "env.depth.width=16", "env.scene.num_obstacles=12",
             "env.scene.num_goals=12", "env.depth.max_boxes=8", "env.depth.max_spheres=8"]  # fmt: skip
    base = (small if quick else []) + list(args.overrides)
    envs = args.envs or ([4] if quick else [1024, 4096, 8192])
    scenes = args.scenes or (["thin"] if quick else list(SCENES))
    backbones = args.backbones or (["ssd_mamba2"] if quick else list(BACKBONES))
    suites = ("env", "depth", "model", "train", "latency") if args.suite == "all" else (args.suite,)
    records = []

    def emit(rec):
        records.append(perf.emit(rec))
        if args.out:
            with open(args.out, "a") as f:
                f.write(json.dumps(rec, default=float) + "\n")

    if "env" in suites:
        for scene in scenes:
            for n in envs:
                for depth in (False, True):
                    emit(perf.bench_env(scene, n, 2 if quick else args.steps, depth, base, repeats=1 if quick else 3))
    if "depth" in suites:
        for scene in [s for s in scenes if s != "flat"] or scenes:
            for n in envs:
                for rec in perf.bench_depth(scene, n, base, repeats=1 if quick else 5, baseline=not args.no_baseline):
                    emit(rec)
    if "model" in suites:
        for backbone in backbones:
            for rec in perf.bench_model(backbone, 16 if quick else 1024, repeats=2 if quick else 10):
                emit(rec)
        for rec in perf.bench_token_sweep(quick):
            emit(rec)
    if "train" in suites:
        train_base = base + (["ppo.num_envs=8", "ppo.unroll_length=4", "ppo.minibatch_size=16", "ppo.num_epochs=1",
                              "model.token_width=32", "model.proprio_hidden=(32,)", "model.head_hidden=(32,)",
                              "model.cnn_layers=((8, 4, 2), (8, 3, 2))"] if quick else [])  # fmt: skip
        for scene in scenes[:1] if quick else ["thin"]:
            for backbone in backbones:
                for rec in perf.bench_train(scene, backbone, train_base, iterations=1 if quick else 3,
                                            breakdown=not (args.no_breakdown or quick)):  # fmt: skip
                    emit(rec)
    if "latency" in suites:
        for backbone in backbones:
            emit(perf.bench_latency(backbone, repeats=5 if quick else 200))
    print()
    perf.print_table(records)
    return 0


if __name__ == "__main__":
    sys.exit(main())
