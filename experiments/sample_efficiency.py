"""Figure "Learning-curve comparison of sample efficiency": return and distance against environment
steps for every backbone of baselines.py, and the steps each needs to reach a fraction of the best
final return.

    python experiments/sample_efficiency.py [--runs experiments/results/baselines/runs]

A folder of seed groups in --runs (<name>/seeds_0-1, <name>/seeds_2-3, ...) is one curve over all
their seeds; so is `--pool LABEL=RUN,RUN,...`, runs of one setting side by side in --runs (checked),
drawn in place of their own curves.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from common import (
    RESULTS,
    check_pools,
    fail,
    holds_runs,
    learning_curves,
    metrics_log,
    output_dir,
    parser,
    plot_curves,
    pool_spec,
    pooled_curves,
    positive_int,
    write_table,
)


def fraction(text: str) -> float:
    """argparse type: a fraction of the best final return, in (0, 1]."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0 < value <= 1:  # also refuses nan
        raise argparse.ArgumentTypeError(f"{text!r} must be a number in (0, 1]")
    return value


def main(argv=None) -> Path:
    p = parser(__doc__)
    p.add_argument("--runs", default=None)
    p.add_argument("--fraction", type=fraction, default=0.5, help="threshold: this fraction of the best final return")
    p.add_argument("--smooth", type=positive_int, default=10, help="iterations per trailing window (1: raw)")
    p.add_argument("--pool", type=pool_spec, action="append", default=[],
                   help="LABEL=RUN,RUN,...: one curve over those runs' seeds, in place of theirs (runs of one setting)")  # fmt: skip
    args = p.parse_args(argv)
    runs = Path(args.runs or RESULTS / "baselines" / "runs")
    out = output_dir(args.out, RESULTS / "sample_efficiency")
    names = sorted(d.name for d in runs.iterdir() if metrics_log(d) or holds_runs(d)) if runs.is_dir() else []
    if not names:
        fail(f"--runs {runs}: no runs in it (expected {runs}/<name>/metrics.jsonl or metrics.jsonl.gz); run experiments/baselines.py first")
    check_pools(args.pool, runs, names)
    series = {n: [n] for n in names}  # curve label -> the runs whose seeds it pools
    for label, members in args.pool:
        for m in members:
            if m not in series:  # a curve replaces its runs' own: each run in one pool at most
                fail(f"--pool {label}: run {m!r} is in an earlier --pool already")
            del series[m]
        series[label] = members
    out.mkdir(parents=True, exist_ok=True)  # only now: refused input leaves no empty --out behind

    def curves(key: str) -> dict:
        return {label: pooled_curves([learning_curves(runs / m, key, args.smooth) for m in members], runs / label)
                if len(members) > 1 else learning_curves(runs / members[0], key, args.smooth)
                for label, members in sorted(series.items())}  # fmt: skip

    ret, dist, coll = curves("episode/return"), curves("episode/distance"), curves("episode/collisions")
    plot_curves(ret, out / "return_vs_steps.png", "episode return", "sample efficiency: return (mean +/- std over seeds)")
    plot_curves(dist, out / "distance_vs_steps.png", "distance moved (m)", "sample efficiency: distance")
    plot_curves(coll, out / "collisions_vs_steps.png", "collisions per episode", "collisions (steps in contact with obstacles)")
    with np.errstate(all="ignore"):
        finals = {n: float(np.nanmean(v[-max(1, len(v) // 10):])) for n, (_, v) in ret.items()}
        best = max(x for x in finals.values() if np.isfinite(x)) if any(np.isfinite(list(finals.values()))) else np.nan
        rows = []
        for n, (steps, v) in ret.items():
            mean = np.nanmean(v, axis=1)
            hit = np.flatnonzero(mean >= args.fraction * best) if np.isfinite(best) and best > 0 else []
            rows.append([n, f"{finals[n]:.2f}", f"{int(steps[hit[0]]):,}" if len(hit) else "not reached"])
    write_table(out, "steps_to_threshold", ["method", "final return", f"env steps to {args.fraction:.0%} of best"], rows)
    return out


if __name__ == "__main__":
    main()
