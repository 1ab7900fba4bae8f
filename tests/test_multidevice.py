"""Data-parallel training across devices equals one device (two CPU devices, in a subprocess so
XLA can be told to split the host into two)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # four programs compiled in a 2-device subprocess (~5 min of CPU)


def test_two_devices_match_one_device():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    script = Path(__file__).with_name("multidevice_check.py")
    result = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-4000:]
    assert "OK: 1 vs 2 devices" in result.stdout
