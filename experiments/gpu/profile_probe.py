"""Where does a training iteration's GPU time go? Traces one call of the jitted train chunk with
jax.profiler (perfetto JSON) and prints device time per thread, per kernel and per model scope.

    python experiments/gpu/profile_probe.py [backbone] [override ...]
"""

import collections
import glob
import gzip
import json
import re
import sys
import tempfile
import time

import jax

from mjx_quad import perf
from mjx_quad.envs import make_env
from mjx_quad.models.policies import make_policy
from mjx_quad.ppo.train_step import make_train_chunk


def load_trace(directory: str) -> list[dict]:
    path = glob.glob(f"{directory}/**/*.json.gz", recursive=True)
    with gzip.open(path[0]) as f:
        return json.load(f)["traceEvents"]


def scope_of(event: dict) -> str:
    """A coarse model/program scope from the HLO op's metadata (JAX name stack), if any."""
    text = " ".join(str(v) for v in event.get("args", {}).values())
    for key, label in (("/depth/", "net: cnn"), ("fusion_", "net: fusion layers"), ("/proprio/", "net: proprio mlp"),
                       ("/head/", "net: head"), ("transpose(jvp", "grad"), ("adam", "optimizer"),
                       ("ray", "depth cast"), ("render", "depth cast")):  # fmt: skip
        if key in text:
            return label
    return "other"


def main(backbone: str = "ssd_mamba2", *overrides: str) -> None:
    cfg = perf.run_config("thin", [f"model.backbone={backbone}", *overrides])
    env = make_env("thin", cfg.env)
    ac = make_policy(cfg.model, env.observation_shapes["proprio"][0], env.observation_shapes["depth"], env.action_size)
    init, chunk = make_train_chunk(env, ac, cfg)
    state = init(jax.random.split(jax.random.PRNGKey(0), 1))
    compiled = chunk.lower(state).compile()
    state, _ = compiled(state)
    jax.block_until_ready(state)
    directory = tempfile.mkdtemp()
    with jax.profiler.trace(directory, create_perfetto_trace=True):
        t0 = time.perf_counter()
        state, _ = compiled(state)
        jax.block_until_ready(state)
        wall = time.perf_counter() - t0
    events = load_trace(directory)
    procs = {e["pid"]: e["args"]["name"] for e in events if e.get("ph") == "M" and e.get("name") == "process_name"}
    threads = {(e["pid"], e["tid"]): e["args"]["name"] for e in events if e.get("ph") == "M" and e.get("name") == "thread_name"}
    spans = [e for e in events if e.get("ph") == "X"]
    per_thread = collections.Counter()
    for e in spans:
        per_thread[(procs.get(e["pid"], "?"), threads.get((e["pid"], e["tid"]), "?"))] += e.get("dur", 0)
    print(f"backbone {backbone} {' '.join(overrides)}: wall {1000 * wall:.1f} ms for one iteration")
    print("device/host time per thread (ms):")
    for (p, t), us in per_thread.most_common(12):
        print(f"  {us / 1000:9.1f}  {p[:40]} | {t[:50]}")
    gpu = [e for e in spans if "GPU" in procs.get(e["pid"], "") or "gpu" in procs.get(e["pid"], "").lower()]
    kernels = [e for e in gpu if "stream" in threads.get((e["pid"], e["tid"]), "").lower()] or gpu
    ops = [e for e in gpu if "xla op" in threads.get((e["pid"], e["tid"]), "").lower()]
    busy = sum(e.get("dur", 0) for e in kernels)
    print(f"kernels: {len(kernels)} events, {busy / 1000:.1f} ms busy ({100 * busy / 1e6 / wall:.0f}% of wall)")
    by_name = collections.Counter()
    count = collections.Counter()
    for e in kernels:
        name = re.sub(r"[._]\d+$", "", e["name"])[:70]
        by_name[name] += e.get("dur", 0)
        count[name] += 1
    print("top kernels (ms, count):")
    for name, us in by_name.most_common(25):
        print(f"  {us / 1000:8.2f} {count[name]:7d}  {name}")
    if ops:
        by_scope = collections.Counter()
        for e in ops:
            by_scope[scope_of(e)] += e.get("dur", 0)
        print("XLA-op time by scope (ms):", {k: round(v / 1000, 1) for k, v in by_scope.most_common()})
        sample = max(ops, key=lambda e: e.get("dur", 0))
        print("longest op:", sample["name"], {k: str(v)[:200] for k, v in sample.get("args", {}).items()})


if __name__ == "__main__":
    main(*sys.argv[1:])
