"""Figure "Mechanism visualisation: selectivity and gating": heatmaps of the SSD-Mamba2 layers'
input-dependent step size dt, input/output projections B and C, and gate silu(z), over a batch of
real observations (tokens x channels, averaged over the batch), for both fusion layers.

    python experiments/selectivity.py --checkpoint experiments/results/baselines/runs/ssd_mamba2
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from common import RESULTS, fail, output_dir, parser, positive_int, pyplot


def main(argv=None) -> Path:
    p = parser(__doc__)  # first: bad arguments fail before jax and the environments load
    p.add_argument("--checkpoint", default=None, help="an ssd_mamba2 run (default: the baselines' run)")
    p.add_argument("--envs", type=positive_int, default=64)
    p.add_argument("--steps", type=positive_int, default=50, help="policy steps before the observations are taken")
    args = p.parse_args(argv)
    out = output_dir(args.out, RESULTS / "selectivity")
    ckpt = Path(args.checkpoint or RESULTS / "baselines" / "runs" / "ssd_mamba2")
    if not ckpt.exists():  # the commonest slip, refused before the environments load
        fail(f"--checkpoint {ckpt} does not exist (an ssd_mamba2 run directory or checkpoint step)")

    import jax
    import jax.numpy as jnp

    plt = pyplot()

    from mjx_quad.checkpoint import CONFIG_FILE, CheckpointError, load_policy, read_config
    from mjx_quad.envs import make_env

    mamba = ("ssd_mamba2", "mamba2_vision")  # the backbones with a dt, B, C and gate to show

    def refuse_other(backbone: str) -> None:
        if backbone not in mamba:
            fail(f"--checkpoint {ckpt} is a {backbone!r} policy; need {' or '.join(mamba)}")

    try:
        if (ckpt / CONFIG_FILE).is_file():  # a run directory: its config names the backbone before any restore
            refuse_other(read_config(ckpt).model.backbone)
        policy = load_policy(ckpt)
    except CheckpointError as e:
        fail(f"--checkpoint {ckpt}: {e}")
    refuse_other(policy.config.model.backbone)  # a checkpoint step directory's, known only once restored
    out.mkdir(parents=True, exist_ok=True)  # only now: a refused checkpoint leaves no empty --out behind
    n, steps = (4, 3) if args.quick else (args.envs, args.steps)
    env = make_env(policy.config.env.scene_name, policy.config.env)

    @jax.jit
    def observations(rng):
        states = jax.vmap(env.reset)(jax.random.split(rng, n))
        states = jax.lax.fori_loop(0, steps, lambda _, s: jax.vmap(env.step)(s, policy.act(s.obs)), states)
        return states.obs

    obs = observations(jax.random.PRNGKey(0))
    norm = policy.normalizer
    nobs = {"proprio": jnp.clip((obs["proprio"] - norm["mean"]) / norm["std"], -10, 10), "depth": obs["depth"]}
    acts = jax.device_get(policy.actor_critic.intermediates(policy.params, nobs))
    layers = sorted(acts)
    names = ("dt", "B", "C", "gate")
    fig, axes = plt.subplots(len(layers), len(names), figsize=(4.2 * len(names), 3.2 * len(layers)), squeeze=False)
    summary = {}
    for i, layer in enumerate(layers):
        for j, name in enumerate(names):
            a = np.asarray(acts[layer][name]).mean(axis=0)  # (tokens, channels)
            im = axes[i, j].imshow(a, aspect="auto", cmap="magma")
            axes[i, j].set_title(f"{layer}: {name}")
            axes[i, j].set_xlabel("channel")
            axes[i, j].set_ylabel("token (0 = proprio)")
            fig.colorbar(im, ax=axes[i, j], fraction=0.046)
            summary[f"{layer}/{name}"] = {"proprio_token_mean": float(a[0].mean()), "visual_tokens_mean": float(a[1:].mean())}
    fig.suptitle(f"selectivity and gating over {n} observations ({ckpt.name}, {policy.step:,} env steps)")
    fig.tight_layout()
    fig.savefig(out / "selectivity.png", dpi=90)
    plt.close(fig)
    (out / "selectivity.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    return out


if __name__ == "__main__":
    main()
