"""How far each run's distance moves between two evaluations of it, and whether a group of runs
moves as one: the per-run change (the `--to` evaluation's distance minus the `--from` one's), and
per --group the mean change over its runs with a one-sample t test of it against zero (two-sided,
the runs as the samples). The walls probe is the case it was made for: `thin` against `thin`
without its side walls, over policies of several settings.

    python experiments/paired_change.py experiments/results/thin_training_24m --name walls_change_cpu \\
        --from thin_cpu --to thin_no_walls_cpu \\
        --group ssd_mamba2=ssd_mamba2,ssd_mamba2_seed1,ssd_mamba2_seed2 --group transformer=transformer,transformer_seed1

--from and --to are names as results_table's --eval takes them (A+B pools the episodes of
eval_A.json and eval_B.json). Unlike a --pool, a group may hold runs of different settings (it asks
how policies respond, not how one setting scores), but every run must have both files, and the two
must differ alike in every run (the table's first line says how). A run of several seeds pairs its
seeds in order. The table goes to RUNS/<--name>.{md,csv} (--out DIR to change the folder); --plot
also draws <--name>.png: each group's per-run changes as dots and their mean +/- one standard error.
"""

from __future__ import annotations

import math
from pathlib import Path

import common
import numpy as np
from common import check_members, check_plain_name, fail, is_run, output_dir, parser, pool_spec, runs_folder, write_table
from results_table import SAME_EVALUATION, evaluation_field, load_evaluation, two_sided_p

HEADER = ["group", "runs", "from: m", "to: m", "change per run: m", "change: mean +/- std", "runs that lose",
          "t", "df", "p (two-sided)"]  # fmt: skip


def run_changes(run: Path, evaluations: tuple[dict, dict]) -> list[tuple[float, float]]:
    """(from, to) distance per seed of `run`, its seeds paired in order."""
    a, b = (e["per_seed"] for e in evaluations)
    if len(a) != len(b):
        fail(f"{run.name}: --from holds {len(a)} seeds and --to {len(b)}; a run's seeds pair one to one")
    return [(x["distance"]["mean"], y["distance"]["mean"]) for x, y in zip(a, b)]


def how_they_differ(a: dict, b: dict) -> dict:
    """{field: (from's value, to's value)} for the evaluation fields in which a and b differ."""
    return {k: (evaluation_field(a, k), evaluation_field(b, k)) for k in SAME_EVALUATION
            if evaluation_field(a, k) != evaluation_field(b, k)}  # fmt: skip


def group_row(label: str, pairs: list[tuple[float, float]]) -> list:
    """One table row over a group's (from, to) distances, one pair per seed."""
    before, after = (np.array(x) for x in zip(*pairs))
    change = after - before
    cells = [label, len(change), f"{before.mean():.2f}", f"{after.mean():.2f}", ", ".join(f"{c:+.2f}" for c in change),
             f"{change.mean():+.2f} +/- {change.std():.2f}", f"{(change < 0).sum()} of {len(change)}"]  # fmt: skip
    sd = change.std(ddof=1) if len(change) > 1 else 0.0
    if sd == 0.0:  # one run, or all alike: no spread to test against
        return cells + ["--"] * 3
    t = change.mean() / (sd / math.sqrt(len(change)))
    return cells + [f"{t:+.2f}", len(change) - 1, f"{two_sided_p(t, len(change) - 1):.2g}"]


def short(name: str) -> str:
    """An evaluation name for a title: 'A+B+C' as 'A (+2 pooled)'."""
    first, *rest = name.split("+")
    return f"{first} (+{len(rest)} pooled)" if rest else first


def plot(groups: list[tuple[str, list[tuple[float, float]], str]], path: Path, title: str) -> None:
    """One row per group (first on top): each run's change as a dot, the mean +/- one standard error
    of it as a bar, p in the row's label."""
    plt = common.pyplot()
    fig, ax = plt.subplots(figsize=(9.5, 0.55 * len(groups) + 1.5))
    for i, (_, pairs, _) in enumerate(groups):
        y = len(groups) - 1 - i
        change = np.array([b - a for a, b in pairs])
        # spread the dots over the row's height in run order, so equal changes do not hide each other
        # (a --group holds two runs or more, so there is always a spread to draw)
        ax.scatter(change, y + np.linspace(-0.22, 0.22, len(change)), s=18, color=f"C{i}", alpha=0.75, zorder=3)
        ax.errorbar(change.mean(), y, xerr=change.std(ddof=1) / math.sqrt(len(change)), fmt="D", color="black", ms=5, capsize=4, zorder=4)
    ax.axvline(0.0, color="grey", lw=1)
    ax.set_yticks(range(len(groups))[::-1], [f"{label} (p {p})" if p != "--" else label for label, _, p in groups])
    ax.set_ylim(-0.6, len(groups) - 0.4)
    ax.set_xlabel("change in distance moved (m), a dot per run; black: mean +/- one standard error")
    ax.set_title(title, fontsize=10)
    ax.grid(axis="x", alpha=0.3)
    common.save_figure(fig, path)


def main(argv=None) -> Path:
    p = parser(__doc__)
    p.add_argument("runs", help="folder of run folders (config.json, summary.json, eval_*.json)")
    p.add_argument("--from", dest="before", required=True, help="the evaluation changed from (A+B pools episodes)")
    p.add_argument("--to", dest="after", required=True, help="the evaluation changed to")
    p.add_argument("--group", type=pool_spec, action="append", required=True, help="LABEL=RUN,RUN,...: one row over their changes")
    p.add_argument("--name", required=True, help="table file name")
    p.add_argument("--plot", action="store_true", help="also <name>.png: each group's per-run changes and their mean")
    args = p.parse_args(argv)
    runs = runs_folder(args.runs)
    choices = [[name.split("+")] for name in (args.before, args.after)]
    for flag, name in (("--from", args.before), ("--to", args.after)):
        for part in name.split("+"):
            check_plain_name(flag, part)
    check_plain_name("--name", args.name)
    found = {d.name: d for d in sorted(runs.iterdir()) if d.is_dir() and is_run(d)}
    for label, members in args.group:
        check_members(f"--group {label}", members, runs, found)
    out = output_dir(args.out, runs)

    pairs, difference = {}, None  # run -> [(from, to)] per seed; how --from and --to differ
    for run in dict.fromkeys(m for _, members in args.group for m in members):
        got = [load_evaluation(found[run], choice) for choice in choices]
        for flag, name, g in zip(("--from", "--to"), (args.before, args.after), got):
            if g is None:
                fail(f"{run}: no {flag} evaluation eval_{name}.json")
        evaluations = (got[0][1], got[1][1])
        differs = how_they_differ(*evaluations)
        if difference is None:
            difference, first = differs, run
        elif differs != difference:
            fail(f"{run}: --from and --to differ in {differs or 'nothing'}, in {first} in {difference or 'nothing'}; "
                 "they must differ alike")  # fmt: skip
        pairs[run] = run_changes(found[run], evaluations)
    grouped = [(label, [p for m in members for p in pairs[m]]) for label, members in args.group]
    rows = [group_row(label, group_pairs) for label, group_pairs in grouped]
    how = "; ".join(f"{k} {a!r} -> {b!r}" for k, (a, b) in difference.items())
    print(f"{args.before} -> {args.after}: they differ in {how or 'nothing'}")
    write_table(out, args.name, HEADER, rows)
    if args.plot:
        groups = [(label, group_pairs, row[-1]) for (label, group_pairs), row in zip(grouped, rows)]
        plot(groups, out / f"{args.name}.png", f"{short(args.before)} -> {short(args.after)}")
    return out


if __name__ == "__main__":
    main()
