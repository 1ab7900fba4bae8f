"""Table "Impact of input frame length": SSD-Mamba2 trained on `thin` with 4, 8 and 16 stacked
depth frames, evaluated on `thin`, `rugged` and `sphere`.

    python experiments/frame_ablation.py --seeds 10
    python experiments/frame_ablation.py --seeds 10 --runs experiments/results/baselines/runs

The 4-frame setting is the baselines' SSD-Mamba2 run; `--runs` reuses it from baselines.py's runs
directory instead of training it again (one run of all the seeds, or seed groups).
`--seeds-per-run K` trains each frame length as seed groups of K seeds (see baselines.py).
"""

from __future__ import annotations

import json
from pathlib import Path

from common import (
    PAPER_FRAMES,
    RESULTS,
    evaluate_seeds,
    fail,
    finished_run_config,
    holds_runs,
    is_run,
    output_dir,
    parser,
    positive_int,
    seed_group_configs,
    total_seeds,
    train_setting,
    write_table,
)


def reusable_four_frame_run(runs: Path, seeds: int) -> Path:
    """runs/ssd_mamba2 (one run, or seed groups), checked to be finished 4-frame SSD-Mamba2 runs on
    thin with `seeds` seeds in all."""
    run = runs / "ssd_mamba2"
    if not (is_run(run) or holds_runs(run)):
        finished_run_config(runs, run)  # fails, naming what is missing
    configs = seed_group_configs(run, runs)
    cfg = next(iter(configs.values()))  # one setting: one backbone, scene and frame count
    found = (cfg.model.backbone, cfg.env.scene_name, cfg.env.depth.frames, total_seeds(configs))
    if found != ("ssd_mamba2", "thin", 4, seeds):
        fail(f"--runs {runs}: {run} is (backbone, scene, frames, seeds) = {found}; "
             f"need ('ssd_mamba2', 'thin', 4, {seeds})")  # fmt: skip
    return run


def main(argv=None) -> Path:
    p = parser(__doc__)
    p.add_argument("--seeds", type=positive_int, default=10)
    p.add_argument("--total-steps", type=positive_int, default=None)
    p.add_argument("--episodes", type=positive_int, default=32)
    p.add_argument("--runs", default=None, help="baselines.py's runs directory: reuse its ssd_mamba2 run as the 4-frame row")
    p.add_argument("--seeds-per-run", type=positive_int, default=None,
                   help="seeds per training program (seed groups; default: all of them in one)")
    args = p.parse_args(argv)
    out = output_dir(args.out, RESULTS / "frame_ablation")
    frames_list, scenes = ((4, 2), ("thin",)) if args.quick else ((4, 8, 16), ("thin", "rugged", "sphere"))
    seeds, episodes = (2, 4) if args.quick else (args.seeds, args.episodes)
    reused = reusable_four_frame_run(Path(args.runs), seeds) if args.runs else None  # checked before any training
    rows, results = [], {}
    for frames in frames_list:
        if frames == 4 and reused:
            run = reused
        else:
            run = train_setting(out / "runs" / f"frames{frames}", "thin", "ssd_mamba2", seeds, args.seeds_per_run,
                                args.quick, frames=frames, total_steps=args.total_steps)  # fmt: skip
        row = [frames]
        for scene in scenes:
            s = evaluate_seeds(run, scene, episodes)["summary"]
            results.setdefault(str(frames), {})[scene] = s
            paper = PAPER_FRAMES.get(frames, {}).get(scene)
            ours = " / ".join("--" if s[k]["mean"] is None else f"{s[k]['mean']:.2f}"
                              for k in ("return", "collision_times", "distance"))  # fmt: skip
            row += [ours, " / ".join(f"{v:.2f}" for v in paper) if paper else "--"]
        rows.append(row)
    header = ["frames"] + [x for scene in scenes for x in (f"{scene}: return / coll / dist", f"paper {scene}")]
    write_table(out, "frames", header, rows)
    (out / "frames.json").write_text(json.dumps(results, indent=2))
    return out


if __name__ == "__main__":
    main()
