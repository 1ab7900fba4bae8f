"""Shared plumbing of the paper experiments: train a run (or reuse a finished one), evaluate it,
write tables (CSV, Markdown, JSON) and learning-curve plots."""

from __future__ import annotations

import argparse
import csv
import gzip
import io
import json
import sys
from pathlib import Path
from typing import NoReturn

import numpy as np

from mjx_quad.cli import names, positive_int  # noqa: F401  (positive_int: the experiments' argparse type, re-exported)
from mjx_quad.xla_flags import apply_default_xla_flags

ROOT = Path(__file__).resolve().parent
RESULTS = ROOT / "results"
sys.path.insert(0, str(ROOT.parent))

# The paper's numbers (shared/reference/paper_tables.md): mean and std of Return, Collision Times,
# Distance Moved (m), 10 runs each.
PAPER = {
    "thin": {
        "proprio_only": ((56.34, 33.37), (571.16, 148.41), (3.29, 0.97)),
        "transformer_vision": ((13.44, 35.07), None, (1.27, 0.88)),
        "mamba2_vision": ((16.75, 38.22), None, (1.54, 1.04)),
        "transformer": ((354.40, 352.59), (202.47, 131.72), (7.55, 5.74)),
        "ssd_mamba2": ((537.67, 307.79), (193.70, 93.61), (10.50, 5.36)),
    },
    "rugged": {
        "proprio_only": ((70.24, 41.11), (735.37, 120.63), (3.44, 1.26)),
        "transformer_vision": ((52.29, 54.78), None, (2.34, 1.48)),
        "mamba2_vision": ((12.07, 62.11), None, (1.68, 1.65)),
        "transformer": ((432.32, 182.28), (560.47, 152.65), (9.22, 3.01)),
        "ssd_mamba2": ((601.62, 289.57), (638.93, 118.38), (11.31, 4.94)),
    },
    "sphere": {
        "proprio_only": ((85.48, 92.37), (482.37, 136.02), (5.50, 2.36)),
        "transformer_vision": ((41.02, 36.82), None, (2.15, 0.91)),
        "mamba2_vision": ((82.74, 45.02), None, (3.87, 0.84)),
        "transformer": ((467.56, 230.68), (163.17, 77.44), (10.26, 4.54)),
        "ssd_mamba2": ((608.47, 344.02), (158.77, 117.62), (12.24, 7.04)),
    },
}
PAPER_FRAMES = {  # frames -> scene -> (return, collisions, distance)
    4: {"thin": (537.67, 193.70, 10.50), "rugged": (601.62, 638.93, 11.31), "sphere": (608.47, 158.77, 12.24)},
    8: {"thin": (492.41, 222.53, 9.77), "rugged": (595.79, 583.77, 11.02), "sphere": (605.49, 142.10, 11.62)},
    16: {"thin": (466.72, 289.33, 8.09), "rugged": (391.48, 658.70, 7.69), "sphere": (609.38, 143.87, 11.64)},
}
BACKBONES = ("proprio_only", "transformer_vision", "mamba2_vision", "transformer", "ssd_mamba2")
# --quick trains one backbone: the loops over backbones are the same for one or five, and each
# backbone costs the CPU test suite a training compile and three evaluation compiles.
QUICK_BACKBONES = ("ssd_mamba2",)


class UsageError(SystemExit):
    """Bad input: exits with code 2 (argparse's), and its str() is the message (what tests match)."""

    def __init__(self, message: str):
        super().__init__(2)
        self.message = message

    def __str__(self) -> str:
        return self.message


def fail(message: str) -> NoReturn:
    """The one `error: ...` line on stderr, then exit code 2: for bad input found after parsing,
    before anything is trained, evaluated or written."""
    print(f"error: {message}", file=sys.stderr)
    raise UsageError(message)


def backbone_list(text: str) -> tuple[str, ...]:
    """argparse type: comma-separated names from BACKBONES, each once; checked whole before any
    backbone trains, so a typo in the last name does not cost the first one's training."""
    chosen = tuple(names(BACKBONES)(text))
    if len(set(chosen)) < len(chosen):
        raise argparse.ArgumentTypeError(f"{text!r} names a backbone twice")
    return chosen


def output_dir(value: str | None, default: Path) -> Path:
    """--out (or `default`), refused at once when it is an existing file: the tables would fail on
    it only after the training or measuring. The directory itself is made when a table is written."""
    out = Path(value) if value else default
    if out.exists() and not out.is_dir():
        fail(f"--out {out} is a file, not a directory")
    return out


def backbone_runs(runs: Path, scene: str = "thin") -> list[str]:
    """The backbones of the finished runs in `runs` (baselines.py's runs directory: runs/<backbone>),
    sorted; each checked, from its config.json, to be a run of that backbone trained on `scene`,
    since the tables label each row by its folder's name and `scene`. Anything else fails at once."""
    from mjx_quad.checkpoint import CONFIG_FILE

    expected = f"expected {runs}/<backbone> with {CONFIG_FILE} and summary.json, <backbone> in {', '.join(BACKBONES)}"
    if not runs.is_dir():
        fail(f"--runs {runs} is not a directory of runs ({expected}); run experiments/baselines.py first")
    if (runs / CONFIG_FILE).exists():
        fail(f"--runs {runs} is one run, not a directory of runs; {expected}")
    found = sorted(d for d in runs.iterdir() if is_run(d) or holds_runs(d))
    if not found:
        fail(f"--runs {runs} holds no runs; {expected}")
    for run in found:
        if run.name not in BACKBONES:
            fail(f"--runs {runs}: run folder {run} is not named after a backbone; {expected}")
        group, cfg = next(iter(seed_group_configs(run, runs).items()))  # one setting: one backbone and scene
        if (cfg.model.backbone, cfg.env.scene_name) != (run.name, scene):
            fail(f"--runs {runs}: {group} is a {cfg.model.backbone!r} run trained on {cfg.env.scene_name!r}; "
                 f"need {run.name!r} trained on {scene!r}")  # fmt: skip
    return [run.name for run in found]


def is_run(path: Path) -> bool:
    """Whether `path` is one training run's directory (a config or a summary in it)."""
    from mjx_quad.checkpoint import CONFIG_FILE

    return (path / CONFIG_FILE).exists() or (path / "summary.json").exists()


def holds_runs(path: Path) -> bool:
    """Whether `path` is a folder of runs (seed groups of one setting)."""
    return path.is_dir() and any(d.is_dir() and is_run(d) for d in path.iterdir())


# A setting's seeds may be trained as several runs, "seed groups" (runs/<backbone>/seeds_0-1,
# seeds_2-3, ...), where one program of all of them does not fit a GPU job; the tables and curves
# pool them. Groups may differ in these fields only: the train section is seeds and bookkeeping
# (logging, checkpoint intervals), and the two networks computed fused or one after the other are
# the same maths.
GROUP_FREE_FIELDS = ("train.", "model.fused_actor_critic")


def seed_group_configs(setting: Path, runs: Path | None = None) -> dict:
    """{run: its RunConfig} of the finished runs holding one setting's seeds, by first seed: the
    setting itself when it is a run (all its seeds in one program), else the runs inside it (seed
    groups). Fails at once, naming them, when a group is unfinished, when two differ in more than
    GROUP_FREE_FIELDS, or share a seed. `runs` (the --runs folder, for the messages) defaults to
    setting's parent."""
    runs = runs or setting.parent
    if is_run(setting):
        return {setting: finished_run_config(runs, setting)}
    groups = sorted(d for d in setting.iterdir() if d.is_dir() and is_run(d)) if setting.is_dir() else []
    if not groups:
        fail(f"{setting}: neither a run nor a folder of runs (seed groups); train it first")
    configs = {g: finished_run_config(runs, g) for g in groups}
    groups.sort(key=lambda g: configs[g].train.seed)
    check_one_setting({g.name: configs[g] for g in groups}, f"{setting}: seed groups")
    check_distinct_seeds({g.name: configs[g] for g in groups}, f"{setting}: seed groups")
    return {g: configs[g] for g in groups}


def check_distinct_seeds(configs: dict, where: str) -> None:
    """Fails, naming the pair, when two of the RunConfigs (by run name) hold a seed in common:
    pooling them would count that seed twice."""
    ordered = sorted(configs, key=lambda name: configs[name].train.seed)
    for a, b in zip(ordered, ordered[1:]):
        ta, tb = configs[a].train, configs[b].train
        if ta.seed + ta.num_seeds > tb.seed:
            fail(f"{where} {a} (seeds {ta.seed}-{ta.seed + ta.num_seeds - 1}) and {b} "
                 f"(seeds {tb.seed}-{tb.seed + tb.num_seeds - 1}) share a seed")  # fmt: skip


def seed_groups(setting: Path, runs: Path | None = None) -> list[Path]:
    """The runs of seed_group_configs, by first seed."""
    return list(seed_group_configs(setting, runs))


def check_pools(pools: list[tuple[str, list[str]]], runs: Path, available) -> None:
    """--pool LABEL=RUN,RUN,... checked before anything is read: every RUN is one of `available`
    (run folders in `runs`), named once, and each pool's runs are one setting with no seed in
    common (else a seed would count twice in the pooled row)."""
    for label, members in pools:
        check_members(f"--pool {label}", members, runs, available)
        configs = {m: finished_run_config(runs, runs / m) for m in members}
        check_one_setting(configs, f"--pool {label}")
        check_distinct_seeds(configs, f"--pool {label}")


def check_members(where: str, members: list[str], runs: Path, available) -> None:
    """Every run of a --pool or --group is one of `available` (run folders in `runs`), named once."""
    for i, m in enumerate(members):
        if m not in available:
            fail(f"{where}: no run {m!r} in {runs}; runs there: {', '.join(available)}")
        if m in members[:i]:
            fail(f"{where}: run {m!r} is named twice; each run's seeds pool once")


def pool_spec(text: str) -> tuple[str, list[str]]:
    """argparse type of --pool: LABEL=RUN,RUN,... (runs of one setting, pooled as seeds of one)."""
    label, sep, runs = text.partition("=")
    names = [r for r in runs.split(",") if r]
    if not sep or not label or len(names) < 2:
        raise argparse.ArgumentTypeError(f"{text!r}: expected LABEL=RUN,RUN,... (two runs or more)")
    return label, names


def check_one_setting(configs: dict, where: str) -> None:
    """Fails, naming the first differing field, unless the RunConfigs (by run name) are one setting:
    equal but for GROUP_FREE_FIELDS. Seeds of different settings must not pool."""
    from mjx_quad.config import to_dict

    flat = {name: _flatten(to_dict(c)) for name, c in configs.items()}
    first, *rest = flat
    for name in rest:
        differ = [k for k in sorted(flat[first].keys() | flat[name].keys())
                  if flat[first].get(k) != flat[name].get(k) and not k.startswith(GROUP_FREE_FIELDS)]  # fmt: skip
        if differ:
            k = differ[0]
            fail(f"{where} {first} and {name} are different settings ({k}={flat[first].get(k)!r} vs "
                 f"{flat[name].get(k)!r}); only seeds of one setting pool")  # fmt: skip


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def finished_run_config(runs: Path, run: Path):
    """The RunConfig of `run`, a run in the --runs folder `runs` whose training finished (it wrote
    summary.json); fails at once, naming both, otherwise."""
    from mjx_quad.checkpoint import CheckpointError, read_config

    if not (run / "summary.json").exists():
        fail(f"--runs {runs}: no finished run at {run} (no summary.json; baselines.py writes it)")
    try:
        return read_config(run)
    except CheckpointError as e:
        fail(f"--runs {runs}: {e}")


def parser(description: str) -> argparse.ArgumentParser:
    apply_default_xla_flags()  # every experiment builds its parser first, before any device use
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--quick", action="store_true", help="tiny CPU-sized runs (what the tests execute)")
    p.add_argument("--out", default=None, help="results directory")
    return p


def quick_overrides(quick: bool) -> list[str]:
    return ["train.log_every=1"] if not quick else []


def train_run(run_dir: Path, scene: str, backbone: str, seeds: int, quick: bool, frames: int = 4,
              total_steps: int | None = None, extra: tuple[str, ...] = (), first_seed: int = 0) -> Path:  # fmt: skip
    """Trains (or reuses, when its summary exists) one multi-seed run of seeds first_seed,
    first_seed + 1, ...; returns its directory."""
    from mjx_quad import train

    if (run_dir / "summary.json").exists():
        return run_dir
    args = ["--env", scene, "--model", backbone, "--num-seeds", str(seeds), "--seed", str(first_seed),
            "--frames", str(frames), "--run-dir", str(run_dir), "--overwrite"]  # fmt: skip
    if quick:
        args += ["--preset", "smoke"]
    if total_steps is not None:  # 0 is refused by train, not read as "the default"
        args += ["--total-steps", str(total_steps)]
    code = train.main(args + list(extra))
    if code != 0:
        raise RuntimeError(f"training {backbone} on {scene} failed with exit code {code}")
    return run_dir


def train_setting(setting: Path, scene: str, backbone: str, seeds: int, seeds_per_run: int | None, quick: bool,
                  frames: int = 4, total_steps: int | None = None) -> Path:  # fmt: skip
    """Trains (or reuses) one setting's `seeds` seeds; returns `setting`. All in one program at
    `setting` (seeds_per_run None, or >= seeds, or `setting` already one run), else as seed groups
    setting/seeds_A-B of seeds_per_run seeds each, one after the other: a finished group is
    reused, so an experiment stopped by a job's time limit goes on with the next group."""
    if seeds_per_run is None or seeds_per_run >= seeds or is_run(setting):
        return train_run(setting, scene, backbone, seeds, quick, frames, total_steps)
    for first in range(0, seeds, seeds_per_run):
        last = min(first + seeds_per_run, seeds) - 1
        train_run(setting / f"seeds_{first}-{last}", scene, backbone, last - first + 1, quick, frames, total_steps,
                  first_seed=first)  # fmt: skip
    return setting


def evaluate_seeds(setting: Path, scene: str, episodes: int) -> dict:
    """The evaluation of a setting on `scene` pooled over its seed groups (see seed_groups):
    {"summary", "per_seed", "groups"}, the summary over all their seeds as one run's would be.
    Each group's figures come from (and are cached by) evaluate_run."""
    from mjx_quad.evaluate import summary_over_seeds

    groups = seed_groups(setting)
    per_seed = [s for g in groups for s in evaluate_run(g, scene, episodes)["per_seed"]]
    return {"summary": summary_over_seeds(per_seed), "per_seed": per_seed, "groups": [g.name for g in groups]}


def total_seeds(configs: dict) -> int:
    """How many seeds a setting's runs hold, over its seed groups (seed_group_configs)."""
    return sum(c.train.num_seeds for c in configs.values())


def evaluate_run(run_dir: Path, scene: str, episodes: int) -> dict:
    """The run's evaluation on `scene` ({"summary": ..., ...}), kept in run_dir/evaluations/ and
    reused while the run's latest checkpoint is the one it evaluated: a table that needs a run's
    figure again (the frame ablation's 4-frame row is the baselines' SSD-Mamba2 run) gets the same
    numbers without evaluating twice. Delete the file to evaluate again."""
    from mjx_quad.checkpoint import manager, write_text_atomic
    from mjx_quad.evaluate import evaluate

    cached = run_dir / "evaluations" / f"{scene}_{episodes}_episodes.json"
    if cached.exists():
        result = json.loads(cached.read_text())
        if result.get("step") == manager(run_dir).latest_step():
            return result
    result = evaluate(str(run_dir), scene, episodes=episodes)
    kept = {k: v for k, v in result.items() if k not in ("trajectory", "env_object")}
    cached.parent.mkdir(exist_ok=True)
    write_text_atomic(cached, json.dumps(kept, indent=2, default=str))
    return result


def metrics_log(run_dir: Path) -> Path | None:
    """A run's metrics log: `metrics.jsonl` as `train` writes it, else `metrics.jsonl.gz` (the
    committed results keep it gzipped, 5x smaller, so the tree stays within the GPU carry); None
    if neither exists."""
    for name in ("metrics.jsonl", "metrics.jsonl.gz"):
        if (run_dir / name).is_file():
            return run_dir / name
    return None


def learning_curves(run_dir: Path, key: str = "episode/return", smooth: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(iterations,) env steps and (iterations, seeds) values of `key`, NaN where no episode ended.

    smooth > 1: per-seed mean over the episodes that ended in the last `smooth` iterations (a
    trailing window weighted by episode count), since one iteration ends only a few episodes."""
    log = metrics_log(run_dir)
    if log is None and holds_runs(run_dir):
        return pooled_curves([learning_curves(g, key, smooth) for g in seed_groups(run_dir)], run_dir)
    if log is None:
        fail(f"{run_dir}: no metrics.jsonl or metrics.jsonl.gz in it")
    text = gzip.decompress(log.read_bytes()).decode() if log.suffix == ".gz" else log.read_text()
    rows = [json.loads(line) for line in text.splitlines()]
    steps = np.asarray([r["env_steps"] for r in rows], float)
    values = np.asarray([r[key] for r in rows], float).reshape(len(rows), -1)
    episodes = np.asarray([r["episodes"] for r in rows], float).reshape(len(rows), -1)
    if smooth > 1:

        def window(x):  # trailing sum over `smooth` iterations, per seed column
            return np.stack([np.convolve(c, np.ones(smooth))[: len(c)] for c in x.T], 1)

        total, count = window(np.where(episodes > 0, values * episodes, 0.0)), window(episodes)
        return steps, np.where(count > 0, total / np.maximum(count, 1e-9), np.nan)
    return steps, np.where(episodes > 0, values, np.nan)


def pooled_curves(curves: list[tuple[np.ndarray, np.ndarray]], setting: Path) -> tuple[np.ndarray, np.ndarray]:
    """Seed groups' curves side by side, (steps,) and (steps, all seeds), on the env steps that every
    group logged (groups may log at different intervals; their settings are the same)."""
    common = curves[0][0]
    for steps, _ in curves[1:]:
        common = np.intersect1d(common, steps)
    if len(common) < min(len(s) for s, _ in curves) // 32 + 1:
        fail(f"{setting}: its seed groups logged at too few env steps in common ({len(common)})")
    return common, np.concatenate([v[np.isin(s, common)] for s, v in curves], axis=1)


def pyplot():
    """matplotlib.pyplot drawing off-screen (Agg), imported when a plot is asked for: the tables need none."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: Path) -> None:
    """`fig` to `path` (PNG at 110 dpi, the size every table's chart is committed at), then closed."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    pyplot().close(fig)


def is_plain_name(name: str) -> bool:
    """A table or evaluation name that stays a file in its folder: not empty, no '/', no leading '.'."""
    return bool(name) and "/" not in name and not name.startswith(".")


def check_plain_name(flag: str, name: str) -> None:
    """The one line refusing `flag`'s value when it is not a plain file name."""
    if not is_plain_name(name):
        fail(f"{flag} {name!r}: a plain file name is expected (no '/' or leading '.'); --out DIR picks the folder")


def runs_folder(text: str) -> Path:
    """A folder of run folders, or the one line saying it is not one."""
    runs = Path(text)
    if not runs.is_dir():
        fail(f"{runs} is not a folder of runs")
    return runs


def plot_curves(curves: dict[str, tuple[np.ndarray, np.ndarray]], path: Path, ylabel: str, title: str) -> None:
    plt = pyplot()
    # Past 10 curves the default colour cycle repeats: two runs would share a colour.
    colours = plt.cm.tab10.colors if len(curves) <= 10 else plt.cm.tab20.colors
    fig, ax = plt.subplots(figsize=(7, 4.2) if len(curves) <= 6 else (9.5, 4.6))
    for (name, (steps, values)), colour in zip(curves.items(), colours):
        with np.errstate(all="ignore"):
            mean, std = np.nanmean(values, axis=1), np.nanstd(values, axis=1)
        ax.plot(steps, mean, label=name, color=colour)
        ax.fill_between(steps, mean - std, mean + std, alpha=0.2, color=colour)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if len(curves) <= 6:
        ax.legend()
    else:  # beside the axes, not over the curves
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    ax.grid(alpha=0.3)
    save_figure(fig, path)


def fmt(ms: dict | tuple | None) -> str:
    if ms is None:
        return "--"
    if isinstance(ms, tuple):
        return f"{ms[0]:.2f} +/- {ms[1]:.2f}"
    return "--" if ms["mean"] is None else f"{ms['mean']:.2f} +/- {ms['std']:.2f}"


def write_table(out: Path, name: str, header: list[str], rows: list[list]) -> None:
    """`name`.csv and `name`.md in `out`, each written whole or not at all (an interrupted run
    leaves the previous table, never a cut one)."""
    from mjx_quad.checkpoint import write_text_atomic  # lazily: it imports jax and orbax (seconds)

    out.mkdir(parents=True, exist_ok=True)
    text = io.StringIO(newline="")
    csv.writer(text).writerows([header, *rows])
    write_text_atomic(out / f"{name}.csv", text.getvalue())
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    write_text_atomic(out / f"{name}.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
