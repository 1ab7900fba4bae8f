"""Table "Model complexity and resource usage": parameters, size, FLOPs and training-step memory
of every backbone beside the paper's, plus the token-count scaling sweep (SSD-Mamba2 vs attention).

    python experiments/complexity_table.py
    python experiments/complexity_table.py --from-json gpu_complexity.json   # tabulate a saved run
"""

from __future__ import annotations

import json
from pathlib import Path

from common import RESULTS, parser, write_table


def main(argv=None) -> Path:
    from mjx_quad import complexity

    p = parser(__doc__)
    p.add_argument("--from-json", default=None, metavar="PATH",
                   help="tabulate the result `python -m mjx_quad.complexity --json PATH` saved (on a GPU, say) instead of measuring here")
    args = p.parse_args(argv)
    out = Path(args.out or RESULTS / "complexity")
    if args.from_json:
        try:
            result = json.loads(Path(args.from_json).read_text())
            if not {"models", "scaling"} <= set(result):
                raise ValueError("it has no 'models' and 'scaling' tables")
        except (OSError, ValueError) as e:
            p.error(f"--from-json {args.from_json}: not a complexity result ({e})")
    else:
        result = complexity.run(quick=args.quick)
    rows = []
    for r in result["models"]:
        paper = r["paper"]
        rows.append([r["backbone"], f"{r['actor_params']:,}", f"{r['reference_sizes']['actor_params']:,}",
                     f"{paper['params']:,}", f"{r['size_mb']:.2f}", f"{r['mflops']:.2f}",
                     f"{r['reference_sizes']['mflops']:.2f}", f"{paper['mflops']:.2f}", f"{r['train_step_mb']:.0f}",
                     f"{paper['allocated_mb']:.0f}"])  # fmt: skip
    write_table(out, "models", ["method", "params (ours, d=128)", "params (ours, reference sizes)", "paper params",
                                "size MB", "MFLOPs", "MFLOPs (reference sizes)", "paper MFLOPs",
                                "train-step MB (XLA, minibatch 1024)", "paper mem. allocated MB"], rows)  # fmt: skip
    sweep = [[r["layer"], r["tokens"], r["batch"], "--" if r["forward_ms"] is None else f"{r['forward_ms']:.2f}",
              "--" if r["train_ms"] is None else f"{r['train_ms']:.2f}", f"{r['train_mb']:.1f}"] for r in result["scaling"]]  # fmt: skip
    write_table(out, "scaling", ["layer", "tokens", "batch", "forward ms", "fwd+bwd ms", "fwd+bwd MB"], sweep)
    (out / "complexity.json").write_text(json.dumps(result, indent=2, default=str))
    return out


if __name__ == "__main__":
    main()
