"""mjx_quad: vision-guided quadruped locomotion on MuJoCo MJX, SSD-Mamba2 fusion, jit-compiled PPO."""

__version__ = "0.1.0"
