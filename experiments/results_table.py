"""A table of the evaluations saved beside a folder of runs (`evaluate --json` files), with seeds of
one setting pooled: the README tables of experiments/results/*, made instead of copied by hand.

    python experiments/results_table.py experiments/results/thin_training_24m --eval thin_cpu,thin
    python experiments/results_table.py experiments/results/thin_training_24m --eval thin_cpu \\
        --pool ssd_mamba2_shared_bf16_3_seeds=ssd_mamba2_shared_bf16,ssd_mamba2_shared_bf16_seeds1-2

Each run folder in RUNS (config.json and summary.json in it) gives a row from its
`eval_<NAME>.json`, the first of the --eval names it has (the file column says which). --pool
LABEL=RUN,RUN,... adds a row over the seeds of those runs, the spread over their seed means, as
one program of all of them would report; they must be one setting (experiments/common.seed_groups
checks the same fields), each named once with no seed in common, and evaluated alike (scene,
episodes, overrides). Rows of runs without
any of the files are left out and listed. A name A+B pools the episodes of eval_A.json and
eval_B.json (one policy on other layouts: `evaluate --eval-seed`) into one row. The table goes to
RUNS/<first --eval name>.{md,csv} (--out DIR and --name NAME to change it).

--compare A,B (rows: run names or --pool labels, each of two seeds or more) adds
RUNS/<name>_compare.{md,csv}: per paper metric, B's mean over seed means minus A's, and Welch's
unequal-variance t test of it (t, Welch-Satterthwaite degrees of freedom, two-sided p), the seed
means taken as the samples; the tables' spread (+/-) stays the population std of the seed means.

    python experiments/results_table.py experiments/results/thin_training_24m --eval thin_cpu \
        --pool ssd=ssd_mamba2,ssd_mamba2_seed1 --pool tf=transformer,transformer_seed1 --compare ssd,tf
"""

from __future__ import annotations

import argparse
import json
import math
import textwrap
from pathlib import Path

import numpy as np
from common import (
    RESULTS,
    check_plain_name,
    check_pools,
    fail,
    fmt,
    is_run,
    output_dir,
    parser,
    pool_spec,
    pyplot,
    runs_folder,
    save_figure,
    write_table,
)

HEADER = ["run", "seeds x episodes", "Return", "Collision Times", "Distance Moved (m)", "spheres", "fall rate",
          "episode length", "file"]  # fmt: skip
# What must match for evaluations to pool, besides the runs' settings. Files from before a field
# existed read as its value then (scene overrides came in session 32, the layouts' seed in 34,
# randomize_only in 39).
SAME_EVALUATION = ("env", "episodes", "steps", "deterministic", "randomize", "randomize_only", "scene_overrides",
                   "eval_seed")  # fmt: skip
BEFORE_FIELD = {"randomize_only": None, "scene_overrides": [], "eval_seed": 1234}  # evaluate's default seed of the layouts
COMPARE_HEADER = ["A", "B", "metric", "seeds A", "seeds B", "A: mean +/- std", "B: mean +/- std", "B - A", "Welch t", "df", "p (two-sided)"]
COMPARED_METRICS = (("return", "Return"), ("collision_times", "Collision Times"), ("distance", "Distance Moved (m)"))


def compare_spec(text: str) -> tuple[str, str]:
    """argparse type of --compare: 'A,B' -> ('A', 'B'), two different row labels."""
    a, sep, b = text.partition(",")
    if not sep or not a or not b or "," in b or a == b:
        raise argparse.ArgumentTypeError(f"{text!r}: expected A,B (two different rows: run names or --pool labels)")
    return a, b


def welch_test(a: list[float], b: list[float]) -> tuple[float, float, float] | None:
    """Welch's t test of mean(b) - mean(a) for samples of unequal variance: (t, Welch-Satterthwaite
    degrees of freedom, two-sided p), or None when both samples are constant. Each needs two values."""
    va, vb = np.var(a, ddof=1) / len(a), np.var(b, ddof=1) / len(b)  # squared standard errors
    if va + vb == 0.0:
        return None
    t = (np.mean(b) - np.mean(a)) / math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))
    return float(t), float(df), two_sided_p(t, df)


def two_sided_p(t: float, df: float) -> float:
    """P(|T| >= |t|) for Student's t with `df` degrees of freedom."""
    from jax.scipy.special import betainc  # lazily, as every experiment imports mjx_quad

    # = I_x(df/2, 1/2) at x = df / (df + t^2), the regularised incomplete beta function.
    return float(betainc(df / 2, 0.5, df / (df + t * t)))


def compare_rows(a: str, b: str, per_seed_a: list[dict], per_seed_b: list[dict]) -> list[list]:
    """The --compare rows of rows `a` and `b` (their per-seed statistics), one per paper metric."""
    rows = []
    for key, metric in COMPARED_METRICS:
        xa, xb = ([p[key]["mean"] for p in ps] for ps in (per_seed_a, per_seed_b))
        cells = [a, b, metric, len(xa), len(xb)]
        if None in xa or None in xb:  # a seed without the metric (no colliding episode)
            rows.append(cells + ["--"] * 6)
            continue
        test = welch_test(xa, xb)
        rows.append(cells + [fmt((np.mean(xa), np.std(xa))), fmt((np.mean(xb), np.std(xb))),
                             f"{np.mean(xb) - np.mean(xa):+.2f}",
                             *(["--"] * 3 if test is None else [f"{test[0]:+.2f}", f"{test[1]:.1f}", f"{test[2]:.2g}"])])  # fmt: skip
    return rows


def read_evaluation(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        fail(f"{path}: not an evaluation JSON ({e})")


def evaluation_field(e: dict, k: str):
    """Evaluation `e`'s field `k`: as BEFORE_FIELD when the file predates it; a pooled evaluation's
    layouts' seeds (a list) sorted, so the same layouts compare equal in any order."""
    v = e.get(k, BEFORE_FIELD.get(k))
    return sorted(v) if k == "eval_seed" and isinstance(v, list) else v


def first_difference(a: dict, b: dict, fields) -> tuple[str, object, object] | None:
    """(field, a's value, b's value) for the first of `fields` in which evaluations a and b differ, or None."""
    for k in fields:
        va, vb = evaluation_field(a, k), evaluation_field(b, k)
        if va != vb:
            return k, va, vb
    return None


def load_evaluation(run: Path, choices: list[list[str]]) -> tuple[str, dict] | None:
    """(file name, evaluation) of the first choice `run` has, or None. A choice [A, B, ...] (the
    --eval name A+B+...) is the episodes of eval_A.json, eval_B.json, ... pooled."""
    for parts in choices:
        paths = [run / f"eval_{part}.json" for part in parts]
        if all(p.is_file() for p in paths):
            parts = [read_evaluation(p) for p in paths]
            return "+".join(p.name for p in paths), parts[0] if len(parts) == 1 else pool_layouts(run, paths, parts)
    return None


def pool_layouts(run: Path, paths: list[Path], parts: list[dict]) -> dict:
    """One evaluation over the episodes of `parts`: the same policy evaluated alike on other layouts."""
    seeds = {}
    alike = [k for k in (*SAME_EVALUATION, "seeds") if k not in ("episodes", "eval_seed")]
    for path, e in zip(paths, parts):
        if differ := first_difference(parts[0], e, alike):
            fail(f"{run}: {paths[0].name} and {path.name} were evaluated differently ({differ[0]}); only the layouts' seed may differ")
        seed = evaluation_field(e, "eval_seed")
        if seed in seeds:
            fail(f"{run}: {seeds[seed]} and {path.name} share the layouts' seed {seed}, so their episodes would count twice")
        seeds[seed] = path.name
    from mjx_quad.evaluate import pool_over_episodes  # lazily, as every experiment imports mjx_quad

    per_seed = [pool_over_episodes([e["per_seed"][i] for e in parts]) for i in range(len(parts[0]["per_seed"]))]
    first = {k: v for k, v in parts[0].items() if k != "summary"}  # its own summary is not the pool's
    return {**first, "episodes": sum(e["episodes"] for e in parts), "eval_seed": list(seeds), "per_seed": per_seed}


def summary_over_seeds(per_seed: list[dict]) -> dict:
    from mjx_quad.evaluate import summary_over_seeds as over_seeds  # lazily, as every experiment imports mjx_quad

    return over_seeds(per_seed)


def row(label: str, s: dict, seeds: int, episodes: int, file: str) -> list:
    """One table row from the summary `s` (summary_over_seeds) of `seeds` seeds."""

    def cell(key: str, digits: int = 2) -> str:
        m = s[key]
        if m["mean"] is None:
            return "--"
        return f"{m['mean']:.{digits}f}" if key in ("spheres", "fall_rate", "episode_length") else \
            f"{m['mean']:.{digits}f} +/- {m['std']:.{digits}f}"  # fmt: skip

    collisions = cell("collision_times")
    if seeds == 1 and s["collision_times"]["mean"] is not None and s["collision_times"]["n"] < episodes:
        collisions += f" ({s['collision_times']['n']} of {episodes})"  # the paper counts colliding episodes only
    return [label, f"{seeds} x {episodes}", cell("return"), collisions, cell("distance"), cell("spheres"),
            cell("fall_rate"), cell("episode_length", 0), file]  # fmt: skip


def plot_distances(distances: list[tuple[str, dict, int]], path: Path, title: str) -> None:
    """Horizontal bars of distance moved per row, in table order, +/- the row's std; rows over
    several seeds are dark, with their spread over the seed means."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 0.45 * len(distances) + 1.4))
    y = list(range(len(distances)))[::-1]  # first row on top, as in the table
    for yi, (_, d, seeds) in zip(y, distances):
        several = seeds > 1
        ax.barh(yi, d["mean"], xerr=d["std"], color="tab:blue" if several else "tab:gray", alpha=0.9 if several else 0.6,
                capsize=3)  # fmt: skip
    ax.set_yticks(y, [f"{label} ({seeds} seeds)" if seeds > 1 else label for label, _, seeds in distances])
    ax.axvline(0.0, color="black", linewidth=0.8)
    ax.set_xlabel("distance moved (m)\n+/- std over episodes (grey), over seed means (blue)")
    ax.set_title(textwrap.fill(title, 70), fontsize=10)  # a pooled name of several files is long
    ax.grid(axis="x", alpha=0.3)
    save_figure(fig, path)


def main(argv=None) -> Path:
    p = parser(__doc__)
    p.add_argument("runs", help="folder of run folders (config.json, summary.json, eval_*.json)")
    p.add_argument("--eval", required=True, help="comma-separated eval_<NAME>.json names (first found per run wins); A+B pools episodes")
    p.add_argument("--pool", type=pool_spec, action="append", default=[], help="LABEL=RUN,RUN,...: one row over their seeds")
    p.add_argument("--name", default=None, help="table file name (default: the first --eval name)")
    p.add_argument("--plot", action="store_true", help="also <name>.png: each row's distance as a bar, +/- its std")
    p.add_argument("--compare", type=compare_spec, action="append", default=[],
                   help="A,B (rows of two seeds or more): also <name>_compare.{md,csv}, B - A and Welch's t test")  # fmt: skip
    args = p.parse_args(argv)
    runs = runs_folder(args.runs)
    names = [n for n in args.eval.split(",") if n]
    if not names:
        fail(f"--eval {args.eval!r} names no evaluation")
    choices = [name.split("+") for name in names]  # each part is read as eval_<part>.json
    file_names = [("--eval", part) for parts in choices for part in parts]
    if args.name is not None:
        file_names.append(("--name", args.name))
    for flag, name in file_names:
        check_plain_name(flag, name)
    out = output_dir(args.out, RESULTS / "tables") if args.out else runs
    found = {d.name: d for d in sorted(runs.iterdir()) if d.is_dir() and is_run(d)}
    check_pools(args.pool, runs, found)  # before anything is read or written
    labels = [*found, *(label for label, _ in args.pool)]
    for pair in args.compare:
        for label in pair:
            if label not in labels:
                fail(f"--compare {','.join(pair)}: no row {label!r}; rows: {', '.join(labels)}")

    evaluations = {name: load_evaluation(run, choices) for name, run in found.items()}
    rows, missing = [], [name for name, e in evaluations.items() if e is None]
    distances = []  # (label, distance {"mean", "std"}, seeds) per row, for --plot
    compared = {}  # label -> (per-seed statistics, one evaluation of the row), for --compare

    def add_row(label: str, per_seed: list[dict], episodes: int, file: str, evaluation: dict) -> None:
        compared[label.strip("*")] = per_seed, evaluation
        summary = summary_over_seeds(per_seed)
        rows.append(row(label, summary, len(per_seed), episodes, file))
        distances.append((label.strip("*"), summary["distance"], len(per_seed)))

    for name, e in evaluations.items():
        if e is not None:
            add_row(name, e[1]["per_seed"], e[1]["episodes"], e[0], e[1])
    for label, members in args.pool:
        got = {m: evaluations[m] for m in members}
        for m, e in got.items():
            if e is None:
                fail(f"--pool {label}: {m} has none of eval_{{{','.join(names)}}}.json")
        first, *rest = members
        for m in rest:
            if differ := first_difference(got[first][1], got[m][1], SAME_EVALUATION):
                k, a, b = differ
                fail(f"--pool {label}: {first} and {m} were evaluated differently ({k}={a!r} vs {b!r})")
        per_seed = [s for m in members for s in got[m][1]["per_seed"]]
        add_row(f"**{label}**", per_seed, got[first][1]["episodes"], " + ".join(got[m][0] for m in members), got[first][1])
    if not rows:
        fail(f"{runs}: no run has any of eval_{{{','.join(names)}}}.json")
    comparisons = []
    for a, b in args.compare:
        where = f"--compare {a},{b}"
        for label in (a, b):
            if label not in compared:
                fail(f"{where}: {label} has none of eval_{{{','.join(names)}}}.json")
            if len(compared[label][0]) < 2:
                fail(f"{where}: {label} is one seed; a t test over seed means needs two or more")
        if differ := first_difference(compared[a][1], compared[b][1], SAME_EVALUATION):
            k, va, vb = differ
            fail(f"{where}: {a} and {b} were evaluated differently ({k}={va!r} vs {vb!r})")
        comparisons += compare_rows(a, b, compared[a][0], compared[b][0])
    table_name = args.name or names[0]
    write_table(out, table_name, HEADER, rows)
    if comparisons:
        write_table(out, f"{table_name}_compare", COMPARE_HEADER, comparisons)
    if args.plot:
        files = " or ".join(" + ".join(f"eval_{part}" for part in parts) for parts in choices)
        plot_distances(distances, out / f"{table_name}.png", f"{runs.name}: {files}")
    if missing:
        print(f"(no eval_{{{','.join(names)}}}.json in: {', '.join(missing)})")
    return out


if __name__ == "__main__":
    main()
