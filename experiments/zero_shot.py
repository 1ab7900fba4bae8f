"""Tables "Zero-shot generalisation": the policies trained on `thin` (baselines.py) evaluated on
`rugged` and `sphere`, the paper's two scenes, and on request on `flat` (an empty plane: does a
policy still walk forward with nothing to see?) and `moving`, which the paper has no rows for.

    python experiments/zero_shot.py [--runs experiments/results/baselines/runs] [--scenes rugged,sphere,flat]
"""

from __future__ import annotations

import json
from pathlib import Path

from common import PAPER, RESULTS, backbone_runs, evaluate_seeds, fmt, names, output_dir, parser, positive_int, write_table

TRANSFER_SCENES = ("rugged", "sphere", "flat", "moving")  # every scene but the training one


def main(argv=None) -> Path:
    p = parser(__doc__)
    p.add_argument("--runs", default=None, help="directory of the baselines' run directories")
    p.add_argument("--episodes", type=positive_int, default=32)
    p.add_argument("--scenes", type=names(TRANSFER_SCENES), default=["rugged", "sphere"],
                   help=f"comma-separated, from {', '.join(TRANSFER_SCENES)} (default: rugged,sphere, the paper's)")  # fmt: skip
    args = p.parse_args(argv)
    runs = Path(args.runs or RESULTS / "baselines" / "runs")
    out = output_dir(args.out, RESULTS / "zero_shot")
    backbones = backbone_runs(runs, "thin")  # the tables say "trained on thin" and look up the paper's row by name
    if args.quick:
        backbones = backbones[:1]
    episodes = 4 if args.quick else args.episodes
    results = {}
    for scene in dict.fromkeys(args.scenes):  # each once, in the order given
        rows = []
        for backbone in backbones:
            s = evaluate_seeds(runs / backbone, scene, episodes)["summary"]
            results.setdefault(scene, {})[backbone] = s
            paper = PAPER.get(scene, {}).get(backbone) or (None, None, None)  # the paper has no flat or moving rows
            rows.append([backbone, fmt(s["return"]), fmt(s["collision_times"]), fmt(s["distance"]), fmt(s["fall_rate"]),
                         fmt(paper[0]), fmt(paper[1]), fmt(paper[2])])  # fmt: skip
        write_table(out, scene, ["method (trained on thin)", "return", "collision times", "distance (m)", "fall rate",
                                 "paper return", "paper collisions", "paper distance (m)"], rows)  # fmt: skip
    (out / "zero_shot.json").write_text(json.dumps(results, indent=2))
    return out


if __name__ == "__main__":
    main()
