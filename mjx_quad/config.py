"""Every setting of a run, in one place: one frozen dataclass per concern, composed into `RunConfig`.

The defaults reproduce the paper's setting (SSD-Mamba2, 4 depth frames of 64x64, PPO with 16,384
samples per iteration, minibatch 1,024, 3 epochs). `PRESETS` holds the named alternatives, and
`apply_overrides` takes `section.field=value` strings from the command line. Library code receives
these objects; nothing below the CLIs parses strings.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from typing import Any

from mjx_quad.models.config import ModelConfig

# --------------------------------------------------------------------------------------------------
# Environment
# --------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class RobotConfig:
    """Actuation and timing of the robot.

    Control runs at 1 / ctrl_dt = 50 Hz over ctrl_dt / sim_dt = 5 physics substeps of 4 ms: the MJX
    quadruped recipe that is stable with one solver iteration (see README, "Robot").
    """

    sim_dt: float = 0.004
    ctrl_dt: float = 0.02
    # Standing pose per leg (abduction, hip, knee), rad; the trunk then sits at about 0.25-0.27 m.
    standing_pose: tuple[float, float, float] = (0.0, 0.9, -1.8)
    # Action a in [-1, 1]^12 maps to q* = standing_pose + action_scale * a (the reference's bounds).
    action_scale: tuple[float, float, float] = (0.05, 0.5, 0.5)
    torque_limit: float = 33.5  # N m, the A1 motor
    # Nominal gains when domain randomisation is off (the middle of the randomised ranges).
    kp: float = 65.0
    kd: float = 0.6
    friction: float = 0.8  # nominal lateral friction of feet and ground
    spawn_height: float = 0.28
    spawn_xy_range: float = 1.0  # base spawns at (0, 0) + U(+-range) in x and y, facing +x

    @property
    def n_substeps(self) -> int:
        return int(round(self.ctrl_dt / self.sim_dt))

    def nominal_factors(self) -> dict[str, float]:
        """The value each domain-randomisation factor (RandomizationConfig's ranges) takes on this
        robot when it is not randomised: scales 1, added friction and latency 0."""
        return {"kp": self.kp, "kd": self.kd, "friction": self.friction, "inertia_scale": 1.0, "mass_scale": 1.0,
                "motor_friction": 0.0, "motor_strength": 1.0, "latency": 0.0}  # fmt: skip

    def validate(self) -> None:
        ratio = self.ctrl_dt / self.sim_dt
        if self.sim_dt <= 0 or self.ctrl_dt <= 0 or abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(
                f"env.robot.ctrl_dt={self.ctrl_dt} must be a positive whole multiple of "
                f"env.robot.sim_dt={self.sim_dt}"
            )
        _positive("env.robot.torque_limit", self.torque_limit)


@dataclasses.dataclass(frozen=True)
class SceneConfig:
    """What an episode's world contains. `SCENES` below names the five task families."""

    terrain: str = "flat"  # "flat" (ground plane) or "rugged" (heightfield)
    obstacle: str = "pillar"  # "none", "pillar" (thin cuboids) or "sphere" (solid spheres)
    num_obstacles: int = 50
    moving: bool = False  # pillars move during the episode (the `moving` scene)
    num_goals: int = 50  # visual-only goal spheres collected for reward; 0 = none
    # Obstacle centres are drawn from a Poisson disc (min spacing) in this rectangle (the reference's).
    obstacle_x: tuple[float, float] = (2.5, 28.5)
    obstacle_y: tuple[float, float] = (-3.0, 3.0)
    min_spacing: float = 1.0
    poisson_tries: int = 160  # dart-throwing candidates per reset (fills 50 slots in ~100 tries)
    pillar_half_size: tuple[float, float, float] = (0.18, 0.18, 0.7)  # 1.4 m tall
    sphere_radius: float = 0.2  # sphere obstacles: same shape as the goals
    # Side walls: one-sided planes facing the corridor at y = +-wall_y (0 disables them).
    wall_y: float = 3.1
    wall_x: tuple[float, float] = (-5.0, 45.0)
    wall_height: float = 1.4
    goal_radius: float = 0.2
    goal_x: tuple[float, float] = (2.0, 30.0)
    goal_y: tuple[float, float] = (-2.2, 2.2)
    goal_reach: float = 0.2  # collected when the base xy comes within this distance
    # Rugged terrain: heights U(0, max_height) per block of block x block vertices at `spacing`,
    # flat (0) within +-spawn_flat_half of the spawn origin and on the border.
    terrain_spacing: float = 0.12
    terrain_block: int = 2
    terrain_max_height: float = 0.05
    terrain_x: tuple[float, float] = (-5.0, 45.0)
    terrain_y: tuple[float, float] = (-3.5, 3.5)
    spawn_flat_half: float = 1.2
    # Moving pillars (reference: ~0.015 m per 16 ms step): speed along x or y, re-drawn periodically.
    obstacle_speed: float = 0.75
    moving_static_fraction: float = 0.2
    moving_redraw_steps: int = 150
    # Physics sees only the nearest obstacles: this many mocap proxies follow the closest active ones.
    collision_proxies: int = 4
    max_obstacle_pairs: int = 4  # per MJX collision function (capsule-box, sphere-box, ...)

    def validate(self) -> None:
        _choice("env.scene.terrain", self.terrain, ("flat", "rugged"))
        _choice("env.scene.obstacle", self.obstacle, ("none", "pillar", "sphere"))
        _non_negative("env.scene.num_obstacles", self.num_obstacles)
        _non_negative("env.scene.num_goals", self.num_goals)
        _positive("env.scene.collision_proxies", self.collision_proxies)
        _positive("env.scene.terrain_block", self.terrain_block)
        if self.moving and self.obstacle != "pillar":
            raise ValueError(f"env.scene.moving=True needs obstacle='pillar', got {self.obstacle!r}")


SCENES: dict[str, SceneConfig] = {
    "thin": SceneConfig(),
    "rugged": SceneConfig(terrain="rugged"),
    "sphere": SceneConfig(obstacle="sphere"),
    "flat": SceneConfig(obstacle="none", num_goals=0, wall_y=0.0),
    "moving": SceneConfig(moving=True),
}
SCENE_DESCRIPTIONS = {
    "thin": "Thin Obstacles & Goals: flat ground, 50 thin pillars in a walled corridor, 50 goal spheres",
    "rugged": "thin's pillars and goals on rugged heightfield ground (<= 5 cm)",
    "sphere": "Sphere Obstacles & Goals: flat ground, 50 solid spheres shaped like the goals",
    "flat": "flat ground, no obstacles, no goals (blind-walking sanity task)",
    "moving": "thin, with pillars that move during the episode",
}


@dataclasses.dataclass(frozen=True)
class DepthConfig:
    """The ray-cast depth camera (camera pose and field of view come from the MJCF camera `depth`)."""

    enabled: bool = True  # off: obs['depth'] stays zeros and no rays are cast (blind policies)
    height: int = 64
    width: int = 64
    frames: int = 4  # stack depth, newest first (paper's ablation: 4, 8, 16)
    near: float = 0.3
    far: float = 10.0
    noise_min_pixels: int = 3  # salt noise: K ~ U{min..max} pixels per frame set to `far`
    noise_max_pixels: int = 30
    max_boxes: int = 24  # culling: nearest objects in the view frustum tested per camera
    max_spheres: int = 24
    # Heightfield cells walked per ray (the rugged caster's cost is linear in it). Rays that run
    # out of steps get the terrain's lowest plane (error <= 5 cm relief / |v_z|). Measured over
    # 1,600 frames of the rugged env under random actions (camera 0.19-0.27 m high): 16 steps left
    # no such pixel, 12 left 4e-6 of them; `bench depth` reports the fraction for its own poses.
    # `hfield_step_bound` gives the count that is exact for any ray (about 20-37 here).
    hfield_steps: int = 16

    @property
    def shape(self) -> tuple[int, int, int]:
        """(frames, height, width): one observation's depth stack."""
        return (self.frames, self.height, self.width)

    def validate(self) -> None:
        for name in ("height", "width", "frames", "max_boxes", "max_spheres", "hfield_steps"):
            _positive(f"env.depth.{name}", getattr(self, name))
        if not 0 < self.near < self.far:
            raise ValueError(f"env.depth.near={self.near}, far={self.far}: need 0 < near < far")
        if not 0 <= self.noise_min_pixels <= self.noise_max_pixels <= self.height * self.width:
            raise ValueError(
                f"env.depth.noise_min_pixels={self.noise_min_pixels}, noise_max_pixels="
                f"{self.noise_max_pixels}: need 0 <= min <= max <= height*width"
            )


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """R = forward <v, e_x> + energy * R_energy + alive * 1 + sphere * K_t (the paper's coefficients).

    R_energy = -sum_j tau_j^2 integrated over the control step (mean over substeps times ctrl_dt,
    N^2 m^2 s): per-step magnitude independent of the control rate, and ~0.01 at stance so it
    never outweighs the alive bonus (unscaled, -||tau||^2 ~ -100 per step would make falling
    over the best policy).
    """

    forward: float = 1.0
    energy: float = 0.005
    alive: float = 0.1
    sphere: float = 100.0  # per goal sphere collected (the reference code's bonus)


@dataclasses.dataclass(frozen=True)
class TerminationConfig:
    """Episodes end on a fall, on being stuck against an obstacle, or (truncation) at the time limit."""

    episode_length: int = 999  # control steps; a time limit is a truncation, bootstrapped by PPO
    min_up_z: float = 0.6  # body z axis . world z below this (tilt > ~53 deg) = fallen
    min_base_height: float = 0.2  # m above the ground plane
    stuck_collision_steps: int = 50  # this many consecutive colliding steps (1 s) = irrecoverable; 0 = off

    def validate(self) -> None:
        _positive("env.termination.episode_length", self.episode_length)
        _non_negative("env.termination.stuck_collision_steps", self.stuck_collision_steps)


@dataclasses.dataclass(frozen=True)
class RandomizationConfig:
    """Per-episode domain randomisation ranges (the paper's table). Off: the nominal robot."""

    enabled: bool = True
    kp: tuple[float, float] = (40.0, 90.0)
    kd: tuple[float, float] = (0.4, 0.8)
    inertia_scale: tuple[float, float] = (0.5, 1.5)  # per robot body
    friction: tuple[float, float] = (0.5, 1.25)  # lateral friction of feet and ground
    mass_scale: tuple[float, float] = (0.8, 1.2)  # per robot body
    motor_friction: tuple[float, float] = (0.0, 0.05)  # N m s / rad
    motor_strength: tuple[float, float] = (0.8, 1.2)  # per motor
    latency: tuple[float, float] = (0.0, 0.04)  # s, delays proprio and depth

    def validate(self) -> None:
        for f in dataclasses.fields(self):
            if f.name == "enabled":
                continue
            lo, hi = getattr(self, f.name)
            if lo > hi or lo < 0:
                raise ValueError(f"env.randomization.{f.name}=({lo}, {hi}): need 0 <= low <= high")

    def only(self, factors: tuple[str, ...], robot: RobotConfig) -> RandomizationConfig:
        """On, with every range outside `factors` pinned to `robot`'s nominal value: a probe of which
        factors a policy is sensitive to (`evaluate --randomize-only latency`)."""
        for name in factors:
            _choice("randomisation factor", name, RANDOMIZATION_FACTORS)
        nominal = robot.nominal_factors()
        pinned = {n: (nominal[n],) * 2 for n in RANDOMIZATION_FACTORS if n not in factors}
        return dataclasses.replace(self, enabled=True, **pinned)


RANDOMIZATION_FACTORS = tuple(f.name for f in dataclasses.fields(RandomizationConfig) if f.name != "enabled")


@dataclasses.dataclass(frozen=True)
class CurriculumConfig:
    """Obstacle density rises linearly from `start_density` to 1 over the first `ramp_fraction` of training."""

    enabled: bool = True
    start_density: float = 0.2
    ramp_fraction: float = 0.5

    def validate(self) -> None:
        if not 0.0 <= self.start_density <= 1.0:
            raise ValueError(f"env.curriculum.start_density={self.start_density} must be in [0, 1]")
        if not 0.0 < self.ramp_fraction <= 1.0:
            raise ValueError(f"env.curriculum.ramp_fraction={self.ramp_fraction} must be in (0, 1]")


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    scene_name: str = "thin"
    scene: SceneConfig = SCENES["thin"]
    robot: RobotConfig = RobotConfig()
    depth: DepthConfig = DepthConfig()
    reward: RewardConfig = RewardConfig()
    termination: TerminationConfig = TerminationConfig()
    randomization: RandomizationConfig = RandomizationConfig()
    curriculum: CurriculumConfig = CurriculumConfig()

    def validate(self) -> None:
        _choice("env", self.scene_name, tuple(SCENES))
        for part in (self.scene, self.robot, self.depth, self.termination, self.randomization, self.curriculum):
            part.validate()


# --------------------------------------------------------------------------------------------------
# PPO and the run
# --------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """The paper's PPO table as defaults. Samples per iteration = num_envs * unroll_length."""

    num_envs: int = 2048
    unroll_length: int = 8  # 2048 x 8 = 16,384 samples per iteration
    minibatch_size: int = 1024
    num_epochs: int = 3
    total_env_steps: int = 1500 * 16384  # the paper's budget, ~24.6 M
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_epsilon: float = 0.2
    entropy_cost: float = 0.005
    value_cost: float = 0.5
    policy_learning_rate: float = 1e-4
    value_learning_rate: float = 1e-4
    lr_schedule: str = "linear"  # "linear" decay to 0 over training (reference code) or "constant"
    adam_eps: float = 1e-5
    max_grad_norm: float = 0.5  # per network
    normalize_advantage: bool = True  # per minibatch
    reward_scaling: float = 1.0
    normalize_observations: bool = True  # running mean/var of proprio
    obs_clip: float = 10.0
    # The first episodes start at uniform random points of the time limit (as legged_gym does):
    # otherwise every environment that survives reaches the limit in the same iteration, and one
    # rollout in every episode_length steps is all fresh starts (the dips of the first GPU curves).
    stagger_episodes: bool = True
    # Final observations of time-limited episodes get their bootstrap value this many rows at a
    # time (as many groups as one step truncates), instead of a value pass over every environment
    # each step; with staggered episodes about num_envs / episode_length truncate per step.
    bootstrap_group: int = 32

    @property
    def samples_per_iteration(self) -> int:
        return self.num_envs * self.unroll_length

    @property
    def num_minibatches(self) -> int:
        return self.samples_per_iteration // self.minibatch_size

    @property
    def num_iterations(self) -> int:
        return max(1, math.ceil(self.total_env_steps / self.samples_per_iteration))

    def validate(self) -> None:
        for name in ("num_envs", "unroll_length", "minibatch_size", "num_epochs", "total_env_steps", "bootstrap_group"):
            _positive(f"ppo.{name}", getattr(self, name))
        if self.samples_per_iteration % self.minibatch_size:
            raise ValueError(
                f"ppo.minibatch_size={self.minibatch_size} must divide num_envs*unroll_length="
                f"{self.samples_per_iteration}"
            )
        _choice("ppo.lr_schedule", self.lr_schedule, ("linear", "constant"))
        if not (0 < self.gamma <= 1 and 0 <= self.gae_lambda <= 1):
            raise ValueError(f"ppo.gamma={self.gamma}, gae_lambda={self.gae_lambda}: need (0, 1] and [0, 1]")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Run management: logging and checkpoint cadence (in PPO iterations)."""

    seed: int = 0
    num_seeds: int = 1  # independent seeds trained side by side in one program (vmapped)
    log_every: int = 10
    checkpoint_every: int = 100
    keep_checkpoints: int = 3
    iterations_per_call: int = 1  # iterations fused in one jitted call between host syncs

    def validate(self) -> None:
        for name in ("num_seeds", "log_every", "checkpoint_every", "keep_checkpoints", "iterations_per_call"):
            _positive(f"train.{name}", getattr(self, name))


@dataclasses.dataclass(frozen=True)
class RunConfig:
    env: EnvConfig = EnvConfig()
    model: ModelConfig = ModelConfig()
    ppo: PPOConfig = PPOConfig()
    train: TrainConfig = TrainConfig()

    def validate(self) -> RunConfig:
        self.env.validate()
        self.model.validate()
        self.ppo.validate()
        self.train.validate()
        if self.model.fused_actor_critic and self.train.num_seeds > 1:
            raise ValueError(
                f"model.fused_actor_critic=True with train.num_seeds={self.train.num_seeds}: the vmapped seeds of a fused "
                "actor-critic crash XLA:CPU; use one seed or model.fused_actor_critic=False"
            )
        return self


# --------------------------------------------------------------------------------------------------
# Presets, overrides, serialisation
# --------------------------------------------------------------------------------------------------


def _smoke(config: RunConfig) -> RunConfig:
    """Tiny sizes for the 2-core CPU: 8 envs, 16x16 depth, a few short iterations."""
    return apply_overrides(
        config,
        [
            "env.depth.height=16",
            "env.depth.width=16",
            "env.depth.max_boxes=8",
            "env.depth.max_spheres=8",
            "env.depth.hfield_steps=12",
            "env.scene.num_obstacles=12",
            "env.scene.num_goals=12",
            "env.termination.episode_length=16",
            "model.token_width=32",
            "model.proprio_hidden=(64, 64)",
            "model.head_hidden=(64, 64)",
            "model.cnn_layers=((16, 4, 2), (32, 3, 2))",
            "ppo.num_envs=8",
            "ppo.unroll_length=8",
            "ppo.minibatch_size=32",
            "ppo.num_epochs=2",
            "ppo.total_env_steps=256",
            "train.log_every=1",
            "train.checkpoint_every=2",
        ],
    )


PRESETS = {"paper": lambda c: c, "smoke": _smoke}


def with_scene(config: RunConfig, scene_name: str) -> RunConfig:
    """The run config with env `scene_name` (one of SCENES) and that scene's defaults."""
    _choice("env", scene_name, tuple(SCENES))
    env = dataclasses.replace(config.env, scene_name=scene_name, scene=SCENES[scene_name])
    return dataclasses.replace(config, env=env)


def apply_overrides(config: Any, overrides: list[str]) -> Any:
    """Applies `a.b.c=value` strings to nested frozen dataclasses; values parse as the field's type."""
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"override {item!r} must look like section.field=value")
        path, raw = item.split("=", 1)
        config = _replace_path(config, path.strip().split("."), raw.strip(), path.strip())
    return config


def _replace_path(obj: Any, keys: list[str], raw: str, full: str) -> Any:
    names = [f.name for f in dataclasses.fields(obj)]
    if keys[0] not in names:
        raise ValueError(f"unknown config field {full!r}; {type(obj).__name__} has: {', '.join(names)}")
    current = getattr(obj, keys[0])
    if len(keys) > 1:
        if not dataclasses.is_dataclass(current):
            raise ValueError(f"config field {full!r}: {keys[0]!r} has no sub-fields")
        return dataclasses.replace(obj, **{keys[0]: _replace_path(current, keys[1:], raw, full)})
    if dataclasses.is_dataclass(current):
        raise ValueError(f"config field {full!r} is a section; set one of its fields instead")
    hint = typing.get_type_hints(type(obj))[keys[0]]
    return dataclasses.replace(obj, **{keys[0]: _parse_value(raw, hint, full)})


def _parse_value(raw: str, hint: Any, full: str) -> Any:
    import ast

    try:
        value = ast.literal_eval(raw)
    except (ValueError, SyntaxError):
        value = raw  # bare strings: scan_impl=chunked
    try:
        return _coerce(value, hint)
    except (TypeError, ValueError) as e:
        raise ValueError(f"config field {full!r}: cannot use {raw!r} ({e})") from None


def _coerce(value: Any, hint: Any) -> Any:
    origin = typing.get_origin(hint)
    if hint is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "false"):
            return value.lower() == "true"
        raise TypeError("expected true/false")
    if hint is int:
        if isinstance(value, bool) or not float(value).is_integer():
            raise TypeError("expected an integer")
        return int(value)
    if hint is float:
        return float(value)
    if hint is str:
        return str(value)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None:
            return None
        return _coerce(value, args[0])
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, (tuple, list)):
            raise TypeError("expected a tuple")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0]) for v in value)
        if len(args) != len(value):
            raise TypeError(f"expected {len(args)} values")
        return tuple(_coerce(v, a) for v, a in zip(value, args))
    return value


def to_dict(config: Any) -> dict:
    return dataclasses.asdict(config)


def to_json(config: RunConfig) -> str:
    return json.dumps(to_dict(config), indent=2, sort_keys=True)


def from_dict(cls: type, data: dict) -> Any:
    """Rebuilds a (nested) frozen dataclass from `to_dict` output; unknown keys are an error."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown config keys {sorted(unknown)}")
    kwargs = {}
    for name, value in data.items():
        hint = hints[name]
        if dataclasses.is_dataclass(hint):
            kwargs[name] = from_dict(hint, value)
        else:
            kwargs[name] = _coerce(value, hint)
    return cls(**kwargs)


def from_json(text: str) -> RunConfig:
    return from_dict(RunConfig, json.loads(text))


# --- validation helpers: one clear line naming the value and what is allowed ----------------------


def _choice(name: str, value: Any, allowed: tuple) -> None:
    if value not in allowed:
        raise ValueError(f"unknown {name} {value!r}; valid: {', '.join(map(str, allowed))}")


def _positive(name: str, value: float) -> None:
    if not value > 0:
        raise ValueError(f"{name}={value} must be > 0")


def _non_negative(name: str, value: float) -> None:
    if not value >= 0:
        raise ValueError(f"{name}={value} must be >= 0")
