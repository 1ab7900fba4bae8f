"""Table "Model complexity and resource usage": parameters, size, FLOPs and training-step memory
of every backbone beside the paper's, plus the token-count scaling sweep (SSD-Mamba2 vs attention).

    python experiments/complexity_table.py
    python experiments/complexity_table.py --from-json gpu_complexity.json   # tabulate a saved run
"""

from __future__ import annotations

import json
from pathlib import Path

from common import RESULTS, output_dir, parser, write_table

# The fields the tables read, per row ("a.b": key b of the object at key a). A saved result is
# checked against them before any file is written: a malformed one then fails in one line, not in
# a KeyError after models.csv is already written.
MODEL_KEYS = ("backbone", "actor_params", "size_mb", "mflops", "train_step_mb", "reference_sizes.actor_params",
              "reference_sizes.mflops", "paper.params", "paper.mflops", "paper.allocated_mb")  # fmt: skip
SCALING_KEYS = ("layer", "tokens", "batch", "forward_ms", "train_ms", "train_mb")


def structure_problem(result) -> str | None:
    """What a loaded complexity result lacks (a table, a row's key), or None when it has it all."""
    if not isinstance(result, dict) or not {"models", "scaling"} <= set(result):
        return "it has no 'models' and 'scaling' tables"
    for table, keys in (("models", MODEL_KEYS), ("scaling", SCALING_KEYS)):
        if not isinstance(result[table], list):
            return f"'{table}' is not a list of rows"
        for i, row in enumerate(result[table]):
            for key in keys:
                value, parts = row, key.split(".")
                for depth, part in enumerate(parts):
                    if not isinstance(value, dict) or part not in value:
                        return f"'{table}' row {i} has no '{'.'.join(parts[: depth + 1])}'"
                    value = value[part]
    return None


def main(argv=None) -> Path:
    from mjx_quad import complexity

    p = parser(__doc__)
    p.add_argument("--from-json", default=None, metavar="PATH",
                   help="tabulate the result `python -m mjx_quad.complexity --json PATH` saved (on a GPU, say) instead of measuring here")
    args = p.parse_args(argv)
    out = output_dir(args.out, RESULTS / "complexity")
    if args.from_json:
        try:
            result = json.loads(Path(args.from_json).read_text())
            problem = structure_problem(result)
            if problem:
                raise ValueError(problem)
            rows, sweep = table_rows(result)  # formatted here: a value of the wrong type also fails before any write
        except (OSError, ValueError, TypeError) as e:
            p.error(f"--from-json {args.from_json}: not a complexity result ({e})")
    else:
        result = complexity.run(quick=args.quick)
        rows, sweep = table_rows(result)
    write_table(out, "models", ["method", "params (ours, d=128)", "params (ours, reference sizes)", "paper params",
                                "size MB", "MFLOPs", "MFLOPs (reference sizes)", "paper MFLOPs",
                                "train-step MB (XLA, minibatch 1024)", "paper mem. allocated MB"], rows)  # fmt: skip
    write_table(out, "scaling", ["layer", "tokens", "batch", "forward ms", "fwd+bwd ms", "fwd+bwd MB"], sweep)
    (out / "complexity.json").write_text(json.dumps(result, indent=2, default=str))
    return out


def table_rows(result: dict) -> tuple[list[list], list[list]]:
    """The models table's rows and the scaling sweep's."""
    rows = []
    for r in result["models"]:
        paper = r["paper"]
        rows.append([r["backbone"], f"{r['actor_params']:,}", f"{r['reference_sizes']['actor_params']:,}",
                     f"{paper['params']:,}", f"{r['size_mb']:.2f}", f"{r['mflops']:.2f}",
                     f"{r['reference_sizes']['mflops']:.2f}", f"{paper['mflops']:.2f}", f"{r['train_step_mb']:.0f}",
                     f"{paper['allocated_mb']:.0f}"])  # fmt: skip
    sweep = [[r["layer"], r["tokens"], r["batch"], "--" if r["forward_ms"] is None else f"{r['forward_ms']:.2f}",
              "--" if r["train_ms"] is None else f"{r['train_ms']:.2f}", f"{r['train_mb']:.1f}"] for r in result["scaling"]]  # fmt: skip
    return rows, sweep


if __name__ == "__main__":
    main()
