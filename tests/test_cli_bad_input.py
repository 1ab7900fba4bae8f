"""`bench`, `viz` and `complexity` refuse bad input before any work: one `error:` line naming the
value and what is allowed, exit code 2, nothing written. Each case runs in this process and fails
before anything compiles, so the file costs seconds."""

from __future__ import annotations

import os

import pytest

from mjx_quad import bench, complexity, viz

CASES = [
    # bench: names and sizes
    (bench, ["model", "--backbones", ","], "argument --backbones: expected one or more of ssd_mamba2,"),
    (bench, ["env", "--scenes", "mars"], "argument --scenes: unknown name 'mars'; valid: thin, rugged,"),
    (bench, ["env", "--steps", "0"], "argument --steps: expected an integer > 0, got '0'"),
    (bench, ["env", "--envs", "4,-1"], "argument --envs: expected comma-separated integers > 0, got '4,-1'"),
    # bench: override values are checked by the config, not by a traceback minutes later
    (bench, ["env", "--quick", "env.depth.height=-3"], "env.depth.height=-3 must be > 0"),
    (bench, ["train", "ppo.num_envs=0"], "ppo.num_envs=0 must be > 0"),
    # bench: where results go
    (bench, ["env", "--quick", "--out", "nodir/x.jsonl"], "--out 'nodir/x.jsonl': directory 'nodir' does not exist"),
    (bench, ["report", "good.jsonl", "--md", "nodir/r.md"], "--md 'nodir/r.md': directory 'nodir' does not exist"),
    (bench, ["report", "good.jsonl", "--md", "."], "--md '.' is a directory; name a file"),
    # bench report: what it reads
    (bench, ["report", "notjson.jsonl"], "notjson.jsonl:2 is not a JSON line written by `bench --out`"),
    (bench, ["report", "foreign.jsonl"], "foreign.jsonl:1 is not a bench measurement: no batch, figure, unit, device"),
    (bench, ["report", "empty.jsonl"], "no measurements in empty.jsonl"),
    # viz
    (viz, ["depth", "--out", "nodir/d.png"], "--out 'nodir/d.png': directory 'nodir' does not exist"),
    (viz, ["depth", "--out", "d.jpg"], "--out 'd.jpg' must end in .png"),
    (viz, ["depth", "foo.bar=1"], "unknown config field 'foo.bar'"),
    (viz, ["depth", "--env", "thin", "env.depth.height=0"], "env.depth.height=0 must be > 0"),
    # complexity
    (complexity, ["--tokens", "0"], "argument --tokens: expected comma-separated integers > 0, got '0'"),
    (complexity, ["--batch", "0"], "argument --batch: expected an integer > 0, got '0'"),
    (complexity, ["--quick", "--json", "nodir/c.json"], "--json 'nodir/c.json': directory 'nodir' does not exist"),
]
GOOD = '{"name": "x/y", "batch": 1, "figure": 2.0, "unit": "ms", "device": "CPU"}\n'


@pytest.mark.parametrize("module, args, message", CASES, ids=[f"{m.__name__.split('.')[-1]}:{' '.join(a)}" for m, a, _ in CASES])
def test_bad_input_fails_at_once_in_one_line(module, args, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))  # bench appends its defaults
    inputs = {"good.jsonl": GOOD, "notjson.jsonl": GOOD + "{oops\n", "foreign.jsonl": '{"name": "x"}\n', "empty.jsonl": ""}
    for name, text in inputs.items():
        (tmp_path / name).write_text(text)
    with pytest.raises(SystemExit) as exit_:
        module.main(args)
    assert exit_.value.code == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    # argparse prints its usage lines, then exactly one error line.
    assert err[-1].startswith(f"{_prog(module)}: error: ") and message in err[-1], err
    assert sum("error" in line for line in err) == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(inputs)  # nothing written


def _prog(module) -> str:
    return f"python -m {module.__name__}"
