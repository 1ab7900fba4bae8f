"""Table "Performance vs. baselines" and the learning-curve figure: the five backbones trained on
`thin`, N seeds each (vmapped in one program), evaluated on `thin`.

    python experiments/baselines.py --seeds 10          # GPU: the paper's budget per backbone
    python experiments/baselines.py --seeds 10 --seeds-per-run 2   # the same, 2 seeds per program
    python experiments/baselines.py --quick             # CPU: tiny, SSD-Mamba2 only

--seeds-per-run K trains each backbone's seeds as seed groups runs/<backbone>/seeds_0-1, ... of K
seeds each, for GPU jobs too short for one program of all of them: run the same command again and
it goes on with the first unfinished group. The table and curves pool the groups.
"""

from __future__ import annotations

import json
from pathlib import Path

from common import (
    BACKBONES,
    PAPER,
    QUICK_BACKBONES,
    RESULTS,
    backbone_list,
    evaluate_seeds,
    fmt,
    learning_curves,
    output_dir,
    parser,
    plot_curves,  # fmt: skip
    positive_int,
    train_setting,
    write_table,
)


def main(argv=None) -> Path:
    p = parser(__doc__)
    # Every argument is checked here, before the first backbone trains (even where --quick then
    # ignores it): a bad value would otherwise surface only in training or evaluation, much later.
    p.add_argument("--seeds", type=positive_int, default=10)
    p.add_argument("--backbones", type=backbone_list, default=None,
                   help=f"comma-separated subset of {', '.join(BACKBONES)}")  # fmt: skip
    p.add_argument("--total-steps", type=positive_int, default=None, help="default: the paper's 24.6 M")
    p.add_argument("--episodes", type=positive_int, default=32)
    p.add_argument("--seeds-per-run", type=positive_int, default=None,
                   help="seeds per training program (seed groups; default: all of them in one)")
    args = p.parse_args(argv)
    out = output_dir(args.out, RESULTS / "baselines")
    backbones = args.backbones or (QUICK_BACKBONES if args.quick else BACKBONES)
    seeds, episodes = (2, 4) if args.quick else (args.seeds, args.episodes)
    rows, curves, results = [], {}, {}
    for backbone in backbones:
        run = train_setting(out / "runs" / backbone, "thin", backbone, seeds, args.seeds_per_run, args.quick,
                            total_steps=args.total_steps)  # fmt: skip
        result = evaluate_seeds(run, "thin", episodes)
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
