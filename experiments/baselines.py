"""Table "Performance vs. baselines" and the learning-curve figure: the five backbones trained on
`thin`, N seeds each (vmapped in one program), evaluated on `thin`.

    python experiments/baselines.py --seeds 10          # GPU: the paper's budget per backbone
    python experiments/baselines.py --quick             # CPU: tiny, SSD-Mamba2 only
"""

from __future__ import annotations

import json
from pathlib import Path

from common import (
    BACKBONES,
    PAPER,
    QUICK_BACKBONES,
    RESULTS,
    evaluate_run,
    fmt,
    learning_curves,
    parser,
    plot_curves,  # fmt: skip
    train_run,
    write_table,
)


def main(argv=None) -> Path:
    p = parser(__doc__)
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--backbones", default=None, help="comma-separated subset")
    p.add_argument("--total-steps", type=int, default=None, help="default: the paper's 24.6 M")
    p.add_argument("--episodes", type=int, default=32)
    args = p.parse_args(argv)
    out = Path(args.out or RESULTS / "baselines")
    backbones = args.backbones.split(",") if args.backbones else (QUICK_BACKBONES if args.quick else BACKBONES)
    seeds, episodes = (2, 4) if args.quick else (args.seeds, args.episodes)
    rows, curves, results = [], {}, {}
    for backbone in backbones:
        run = train_run(out / "runs" / backbone, "thin", backbone, seeds, args.quick, total_steps=args.total_steps)
        result = evaluate_run(run, "thin", episodes)
        results[backbone] = result["summary"]
        s = result["summary"]
        paper = PAPER["thin"][backbone]
        rows.append([backbone, fmt(s["return"]), fmt(s["collision_times"]), fmt(s["distance"]), fmt(s["spheres"]),
                     fmt(s["fall_rate"]), fmt(paper[0]), fmt(paper[1]), fmt(paper[2])])  # fmt: skip
        curves[backbone] = learning_curves(run)
    header = ["method", "return", "collision times", "distance (m)", "spheres", "fall rate",
              "paper return", "paper collisions", "paper distance (m)"]  # fmt: skip
    write_table(out, "thin", header, rows)
    (out / "thin.json").write_text(json.dumps(results, indent=2))
    plot_curves(curves, out / "learning_curves.png", "episode return", "thin: return during training (mean +/- std over seeds)")
    return out


if __name__ == "__main__":
    main()
