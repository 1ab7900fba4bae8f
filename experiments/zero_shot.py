"""Tables "Zero-shot generalisation": the policies trained on `thin` (baselines.py) evaluated on
`rugged` and `sphere`.

    python experiments/zero_shot.py [--runs experiments/results/baselines/runs]
"""

from __future__ import annotations

import json
from pathlib import Path

from common import PAPER, RESULTS, evaluate_run, fmt, parser, write_table


def main(argv=None) -> Path:
    p = parser(__doc__)
    p.add_argument("--runs", default=None, help="directory of the baselines' run directories")
    p.add_argument("--episodes", type=int, default=32)
    args = p.parse_args(argv)
    runs = Path(args.runs or RESULTS / "baselines" / "runs")
    out = Path(args.out or RESULTS / "zero_shot")
    if not runs.is_dir():
        raise SystemExit(f"error: no baseline runs in {runs}; run experiments/baselines.py first")
    backbones = sorted(d.name for d in runs.iterdir() if (d / "summary.json").exists())
    if args.quick:
        backbones = backbones[:1]
    episodes = 4 if args.quick else args.episodes
    results = {}
    for scene in ("rugged", "sphere"):
        rows = []
        for backbone in backbones:
            s = evaluate_run(runs / backbone, scene, episodes)["summary"]
            results.setdefault(scene, {})[backbone] = s
            paper = PAPER[scene].get(backbone)
            rows.append([backbone, fmt(s["return"]), fmt(s["collision_times"]), fmt(s["distance"]), fmt(s["fall_rate"]),
                         fmt(paper[0]), fmt(paper[1]), fmt(paper[2])])  # fmt: skip
        write_table(out, scene, ["method (trained on thin)", "return", "collision times", "distance (m)", "fall rate",
                                 "paper return", "paper collisions", "paper distance (m)"], rows)  # fmt: skip
    (out / "zero_shot.json").write_text(json.dumps(results, indent=2))
    return out


if __name__ == "__main__":
    main()
