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
"""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

from common import (
    RESULTS,
    check_plain_name,
    check_pools,
    fail,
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

    evaluations = {name: load_evaluation(run, choices) for name, run in found.items()}
    rows, missing = [], [name for name, e in evaluations.items() if e is None]
    distances = []  # (label, distance {"mean", "std"}, seeds) per row, for --plot

    def add_row(label: str, per_seed: list[dict], episodes: int, file: str) -> None:
        summary = summary_over_seeds(per_seed)
        rows.append(row(label, summary, len(per_seed), episodes, file))
        distances.append((label.strip("*"), summary["distance"], len(per_seed)))

    for name, e in evaluations.items():
        if e is not None:
            add_row(name, e[1]["per_seed"], e[1]["episodes"], e[0])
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
        add_row(f"**{label}**", per_seed, got[first][1]["episodes"], " + ".join(got[m][0] for m in members))
    if not rows:
        fail(f"{runs}: no run has any of eval_{{{','.join(names)}}}.json")
    table_name = args.name or names[0]
    write_table(out, table_name, HEADER, rows)
    if args.plot:
        files = " or ".join(" + ".join(f"eval_{part}" for part in parts) for parts in choices)
        plot_distances(distances, out / f"{table_name}.png", f"{runs.name}: {files}")
    if missing:
        print(f"(no eval_{{{','.join(names)}}}.json in: {', '.join(missing)})")
    return out


if __name__ == "__main__":
    main()
