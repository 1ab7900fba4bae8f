"""Which domain-randomisation factors move each policy: the distance every run walks under several
evaluation conditions (nominal, `evaluate --randomize-only FACTORS`, `--randomize`), each pooled over
its layout sets, and its change from the first condition in standard errors of the difference (the
two sets of episodes counted as independent). A table, and with --plot a chart.

    python experiments/factor_probe.py experiments/results/thin_training_24m --name thin_factors_cpu --plot \\
        --condition nominal=thin_cpu+thin_cpu_layouts1+thin_cpu_layouts2 \\
        --condition latency=thin_lat_cpu+thin_lat_cpu_layouts1+thin_lat_cpu_layouts2

--interaction A,B,AB (labels of conditions) adds how far the pair falls from the sum of its two
changes: (AB - baseline) - (A - baseline) - (B - baseline), with its standard error (the four sets of
episodes counted as independent). AB must randomise exactly the factors of A and B together.

Each --condition is LABEL=EVAL, EVAL a name as results_table's --eval takes it (A+B pools the
episodes of eval_A.json and eval_B.json); the first is the baseline. A run gets a row only with
every condition's files (the rest are listed). Each condition must have been evaluated as the
baseline was but for the randomisation (scene, episodes, steps, deterministic actions, scene
overrides, the layouts' seeds), and of one training seed: the standard errors are over episodes.
The table goes to RUNS/<--name>.{md,csv} (--out DIR to change the folder).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from common import check_plain_name, fail, is_plain_name, is_run, output_dir, parser, pyplot, runs_folder, save_figure, write_table
from results_table import SAME_EVALUATION, first_difference, load_evaluation

# Everything but the randomisation (what the conditions are meant to differ in) must match.
ALIKE = tuple(k for k in SAME_EVALUATION if k not in ("randomize", "randomize_only"))


def condition_spec(text: str) -> tuple[str, list[list[str]]]:
    """'LABEL=A+B' -> ('LABEL', [['A', 'B']]), the choice results_table.load_evaluation reads."""
    label, sep, name = text.partition("=")
    parts = name.split("+")
    if not sep or not label or not all(is_plain_name(p) for p in parts):
        raise argparse.ArgumentTypeError(f"{text!r}: expected LABEL=EVAL, EVAL plain eval_<NAME>.json names joined by '+'")
    return label, [parts]


def distance(run: Path, label: str, evaluation: dict) -> tuple[float, float]:
    """(mean, standard error) of the distance over the evaluation's episodes."""
    if len(evaluation["per_seed"]) != 1:
        fail(f"{run.name}: condition {label} holds {len(evaluation['per_seed'])} seeds; the probe compares one seed's episodes")
    d = evaluation["per_seed"][0]["distance"]
    return d["mean"], d["std"] / math.sqrt(d["n"])


def check_alike(run: Path, labels: list[str], evaluations: list[dict]) -> None:
    """Every condition evaluated as the baseline was, but for the randomisation."""
    for label, e in zip(labels[1:], evaluations[1:]):
        if differ := first_difference(evaluations[0], e, ALIKE):
            k, a, b = differ
            fail(f"{run.name}: conditions {labels[0]} and {label} were evaluated differently ({k}={a!r} vs {b!r})")


def interaction_spec(text: str) -> tuple[str, str, str]:
    """'A,B,AB' -> ('A', 'B', 'AB'): condition labels, the pair last."""
    parts = text.split(",")
    if len(parts) != 3 or not all(parts):
        raise argparse.ArgumentTypeError(f"{text!r}: expected A,B,AB, three condition labels (the pair last)")
    return parts[0], parts[1], parts[2]


def check_interaction_labels(interactions: list[tuple[str, str, str]], labels: list[str]) -> None:
    """Each label an --interaction names is a condition after the baseline."""
    for a, b, ab in interactions:
        for label in (a, b, ab):
            if label not in labels[1:]:
                fail(f"--interaction {a},{b},{ab}: {label!r} is not a condition after the baseline ({', '.join(labels[1:])})")


def check_interaction_factors(interactions: list[tuple[str, str, str]], described: dict[str, str]) -> None:
    """AB randomises exactly A's and B's factors, and A and B share none."""
    for a, b, ab in interactions:
        fa, fb, fab = (None if described[x] in ("off", "all factors") else set(described[x].split(",")) for x in (a, b, ab))
        if fa is None or fb is None or fa & fb or fa | fb != fab:
            fail(f"--interaction {a},{b},{ab}: {ab} randomised {described[ab]}, not {described[a]} and {described[b]} together")


def interaction(stats: dict[str, tuple[float, float]], baseline: str, a: str, b: str, ab: str) -> tuple[float, float]:
    """(AB - A - B + baseline, its standard error) in metres."""
    mean = stats[ab][0] - stats[a][0] - stats[b][0] + stats[baseline][0]
    return mean, math.sqrt(sum(stats[x][1] ** 2 for x in (ab, a, b, baseline)))


def randomisation(evaluation: dict) -> str:
    only = evaluation.get("randomize_only")
    return ",".join(only) if only else ("all factors" if evaluation.get("randomize") else "off")


def plot(rows: list[tuple[str, list[tuple[float, float]]]], labels: list[str], path: Path, title: str) -> None:
    """Per run, one horizontal bar per condition, +/- one standard error; runs in table order."""
    plt = pyplot()
    k = len(labels)
    height = 0.8 / k
    fig, ax = plt.subplots(figsize=(9.5, 0.25 * k * len(rows) + 1.6))
    for i, (_, stats) in enumerate(rows):
        y0 = len(rows) - 1 - i  # first row on top
        for j, (mean, se) in enumerate(stats):
            ax.barh(y0 + 0.4 - (j + 0.5) * height, mean, height, xerr=se, capsize=2, color=f"C{j}",
                    label=labels[j] if i == 0 else None)  # fmt: skip
    ax.set_yticks(range(len(rows))[::-1], [run for run, _ in rows])
    ax.set_ylim(-0.5, len(rows) - 0.5)
    ax.set_xlabel("distance moved (m), +/- one standard error over episodes")
    ax.set_title(title, fontsize=10)
    ax.grid(axis="x", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # outside: never over a bar
    save_figure(fig, path)


def main(argv=None) -> Path:
    p = parser(__doc__)
    p.add_argument("runs", help="folder of run folders (config.json, summary.json, eval_*.json)")
    p.add_argument("--condition", type=condition_spec, action="append", required=True,
                   help="LABEL=EVAL, repeated; the first is the baseline")  # fmt: skip
    p.add_argument("--interaction", type=interaction_spec, action="append", default=[],
                   help="A,B,AB: condition labels; adds AB's change less A's and B's")  # fmt: skip
    p.add_argument("--name", required=True, help="table file name")
    p.add_argument("--plot", action="store_true", help="also <name>.png: the distances as grouped bars")
    args = p.parse_args(argv)
    runs = runs_folder(args.runs)
    labels = [label for label, _ in args.condition]
    if len(labels) < 2 or len(set(labels)) < len(labels):
        fail(f"--condition labels {labels}: need two or more, each once (the first is the baseline)")
    check_interaction_labels(args.interaction, labels)
    check_plain_name("--name", args.name)
    out = output_dir(args.out, runs)

    found = [d for d in sorted(runs.iterdir()) if d.is_dir() and is_run(d)]
    table, missing, described, scenes = [], [], {}, set()
    for run in found:
        got = [load_evaluation(run, choice) for _, choice in args.condition]
        if any(g is None for g in got):
            missing.append(run.name)
            continue
        evaluations = [e for _, e in got]
        check_alike(run, labels, evaluations)
        scenes.add(evaluations[0]["env"])
        for label, e in zip(labels, evaluations):
            if described.setdefault(label, factors := randomisation(e)) != factors:
                fail(f"{run.name}: condition {label} randomised {factors}, other runs {described[label]}")
        table.append((run.name, [distance(run, label, e) for label, e in zip(labels, evaluations)]))
    if not table:
        fail(f"{runs}: no run has the files of every condition ({', '.join(labels)})")
    check_interaction_factors(args.interaction, described)
    table.sort(key=lambda r: -r[1][0][0])  # by the baseline's distance, longest first

    header = ["run", f"{labels[0]}: m (s.e.)"]
    for label in labels[1:]:
        header += [f"{label}: m (s.e.)", f"{label}: change (in s.e.)"]
    header += [f"{a} x {b}: m (in s.e.)" for a, b, _ in args.interaction]
    rows = []
    for run, stats in table:
        (m0, s0), cells = stats[0], [run, f"{stats[0][0]:.2f} ({stats[0][1]:.2f})"]
        for m, s in stats[1:]:
            cells += [f"{m:.2f} ({s:.2f})", f"{m - m0:+.2f} ({(m - m0) / math.hypot(s, s0):+.1f})"]
        by_label = dict(zip(labels, stats))
        for a, b, ab in args.interaction:
            m, s = interaction(by_label, labels[0], a, b, ab)
            cells.append(f"{m:+.2f} ({m / s:+.1f})")
        rows.append(cells)
    write_table(out, args.name, header, rows)
    print("randomised: " + "; ".join(f"{label}: {described[label]}" for label in labels))
    if args.plot:
        plot(table, labels, out / f"{args.name}.png", f"{runs.name} on {', '.join(sorted(scenes))}: distance under each condition")
    if missing:
        print(f"(not every condition's files in: {', '.join(missing)})")
    return out


if __name__ == "__main__":
    main()
