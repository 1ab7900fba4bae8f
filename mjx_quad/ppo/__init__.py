"""PPO in Brax's functional style: rollout, GAE, losses and the jitted training iteration."""

# Brax (imported by train_step) imports mujoco.mjx, which prints a Warp notice unless we import it first.
import mjx_quad._mjx  # noqa: F401
