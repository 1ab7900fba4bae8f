"""The CLIs' default XLA flags: added when absent, never overriding the user's own setting."""

from mjx_quad.xla_flags import DEFAULT_FLAGS, apply_default_xla_flags

FLAG = "--xla_gpu_experimental_enable_fusion_autotuner"


def test_default_flag_is_added_to_empty_and_to_other_flags():
    env = {}
    assert apply_default_xla_flags(env) == f"{FLAG}=false" and FLAG + "=false" in DEFAULT_FLAGS
    env = {"XLA_FLAGS": "--xla_dump_to=/tmp/x"}
    assert apply_default_xla_flags(env) == f"--xla_dump_to=/tmp/x {FLAG}=false"


def test_user_setting_wins_and_repeated_calls_do_not_duplicate():
    env = {"XLA_FLAGS": f"{FLAG}=true"}
    assert apply_default_xla_flags(env) == f"{FLAG}=true"
    env = {}
    apply_default_xla_flags(env)
    assert apply_default_xla_flags(env) == f"{FLAG}=false"
