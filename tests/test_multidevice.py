"""Data-parallel training across devices equals one device (two CPU devices, in a subprocess so
XLA can be told to split the host into two), and across two processes (jax.distributed) equals
one process with two devices."""

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from mjx_quad import checkpoint

pytestmark = pytest.mark.slow  # four programs compiled in a 2-device subprocess (~5 min of CPU)


def test_two_devices_match_one_device():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    script = Path(__file__).with_name("multidevice_check.py")
    result = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-4000:]
    assert "OK: 1 vs 2 devices" in result.stdout


# Two iterations (one per jitted call, a checkpoint after each) of the blind policy on flat ground.
RUN = ("--env", "flat", "--model", "proprio_only", "--preset", "smoke", "--total-steps", "128",
       "train.iterations_per_call=1", "train.checkpoint_every=1")  # fmt: skip


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def test_two_processes_train_as_one_process_with_two_devices(tmp_path):
    """`--coordinator` (jax.distributed, two CPU processes of one device each, gloo collectives)
    runs the same sharded program as one process with two devices: the same parameters and metrics,
    one set of run files written by process 0, and a checkpoint any single process can load."""
    base = dict(os.environ, JAX_PLATFORMS="cpu")
    base.pop("XLA_FLAGS", None)
    train = [sys.executable, "-m", "mjx_quad.train", *RUN]
    coordinator = f"localhost:{_free_port()}"
    procs = [
        subprocess.Popen([*train, "--run-dir", str(tmp_path / "hosts"), "--coordinator", coordinator,
                          "--num-processes", "2", "--process-id", str(i)], env=base, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
        for i in range(2)
    ]
    two_devices = dict(base, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    reference = subprocess.run([*train, "--run-dir", str(tmp_path / "devices")], env=two_devices,
                               capture_output=True, text=True, timeout=900)  # fmt: skip
    outputs = [p.communicate(timeout=900) for p in procs]
    assert reference.returncode == 0, reference.stderr[-3000:]
    for p, (_, err) in zip(procs, outputs):
        assert p.returncode == 0, err[-3000:]
    assert "2 x cpu, 2 processes" in outputs[0][0] and "it     2/2" in outputs[0][0]
    assert "it " not in outputs[1][0], "process 1 must leave the console to process 0"

    logs = {name: [json.loads(line) for line in (tmp_path / name / "metrics.jsonl").read_text().splitlines()]
            for name in ("hosts", "devices")}  # fmt: skip
    assert [r["iteration"] for r in logs["hosts"]] == [1, 2]
    for a, b in zip(logs["hosts"], logs["devices"]):
        for k in ("reward_per_step", "loss/value_loss", "loss/policy_loss", "episodes"):
            np.testing.assert_allclose(a[k], b[k], rtol=1e-6, atol=1e-7, err_msg=k)
    hosts, devices = checkpoint.load_policy(tmp_path / "hosts"), checkpoint.load_policy(tmp_path / "devices")
    assert hosts.step == devices.step == 128
    for a, b in zip(jax.tree.leaves(hosts.params), jax.tree.leaves(devices.params)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(np.asarray(hosts.normalizer["mean"]), np.asarray(devices.normalizer["mean"]), rtol=1e-6)
