"""The quadruped environments: `reset(rng) -> EnvState`, `step(state, action) -> EnvState`.

Pure single-environment functions in Brax style; `jax.vmap` adds the batch and `jax.jit` compiles.
One class per task family (thin, rugged, sphere, flat, moving) on a shared `QuadrupedEnv` base that
owns the robot, PD control, observations, reward, termination and episode metrics.

`step` resets finished episodes itself, drawing a brand-new layout, terrain and robot for each: a
cached first state (Brax's AutoResetWrapper) would replay one layout forever. The returned state
then holds the new episode's first observation in `obs` and the finished episode's last one in
`final_obs` (for the value bootstrap at a time limit).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from mjx_quad._mjx import mjx
from mjx_quad.config import SCENES, EnvConfig, with_scene
from mjx_quad.envs import depth as depth_lib
from mjx_quad.envs import randomize, robot, scenes, terrain
from mjx_quad.envs.randomize import PhysicsParams
from mjx_quad.envs.scenes import Layout

Obs = dict  # {"proprio": (93,), "depth": (frames, H, W)}
SENSOR_SIZE = 4 + robot.NUM_JOINTS + 3 + 1  # roll, pitch, rates | q (12) | base xyz | yaw


@struct.dataclass
class EpisodeStats:
    """Running totals of the current episode."""

    reward: jax.Array  # return so far
    start_x: jax.Array  # base x at reset
    collisions: jax.Array  # control steps with a non-foot robot part touching an obstacle or wall
    spheres: jax.Array  # goal spheres collected
    stuck: jax.Array  # consecutive colliding control steps
    length: jax.Array  # control steps


@struct.dataclass
class EnvInfo:
    rng: jax.Array
    density: jax.Array  # curriculum: active fraction of obstacles for episodes starting now
    layout: Layout
    params: PhysicsParams
    sensor_ring: jax.Array  # (latency + 1, SENSOR_SIZE) raw readings per substep, newest first
    seen_base: jax.Array  # (3,) base position as last observed (for the displacement block)
    imu: jax.Array  # (history, 4) newest first
    joint_angles: jax.Array  # (history, 12)
    last_action: jax.Array  # (history, 12) joint targets sent
    displacement: jax.Array  # (history, 3)
    frames: jax.Array  # (frames + max latency, H, W) normalised depth frames, newest first
    episode: EpisodeStats


@struct.dataclass
class EnvState:
    data: mjx.Data
    obs: Obs
    reward: jax.Array
    done: jax.Array  # the transition ended an episode (terminated or truncated); `obs` is a reset
    truncated: jax.Array  # ended by the time limit only
    final_obs: Obs  # last observation of the episode that just ended (== obs when not done)
    metrics: dict  # the ended episode's totals, valid where done
    info: EnvInfo


METRIC_NAMES = ("return", "distance", "collisions", "spheres", "fell", "length")


class QuadrupedEnv:
    """Shared robot, control, observation, reward and termination. Subclasses pick the scene."""

    scene_name: str = "thin"

    def __init__(self, config: EnvConfig | None = None):
        config = config or with_scene_env(self.scene_name)
        config.validate()
        self.config = config
        self.scene = config.scene
        self.grid = terrain.terrain_grid(self.scene) if self.scene.terrain == "rugged" else None

        self.mj_model = scenes.build_model(self.scene, full=False)
        # This process's own device: mjx's default, jax.devices()[0], belongs to process 0 when
        # training spans several processes (jax.distributed), and others cannot read it.
        self.mjx_model = mjx.put_model(self.mj_model, device=jax.local_devices()[0])
        self._full_model = scenes.build_model(self.scene, full=True)
        m = self.mj_model

        self._trunk = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "trunk")
        self._robot_bodies = np.arange(self._trunk, m.nbody)[
            [m.body_rootid[b] == self._trunk for b in range(self._trunk, m.nbody)]
        ]
        name2geom = functools.partial(mujoco.mj_name2id, m, mujoco.mjtObj.mjOBJ_GEOM)
        self._ground = name2geom("ground")
        feet = np.asarray([name2geom(n) for n in robot.FOOT_GEOMS])
        self._friction_geoms = np.concatenate([[self._ground], feet])
        # Geom-id lookup tables for counting collisions from MJX's contact list.
        self._is_body_geom = np.zeros(m.ngeom, bool)
        self._is_body_geom[[name2geom(n) for n in robot.BODY_GEOMS]] = True
        self._is_obstacle_geom = np.zeros(m.ngeom, bool)
        self._is_obstacle_geom[scenes.geom_ids(m, "proxy_")] = True
        for wall in ("wall_left", "wall_right"):
            if name2geom(wall) >= 0:
                self._is_obstacle_geom[name2geom(wall)] = True
        self._proxy_mocap = scenes.mocap_ids(m, "proxy_")

        cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "depth")
        if cam < 0 or m.cam_bodyid[cam] != self._trunk:
            raise ValueError("the robot MJCF needs a camera named 'depth' on the trunk body")
        cam_mat = np.zeros(9)
        mujoco.mju_quat2Mat(cam_mat, m.cam_quat[cam])
        self._cam_pos_local = jnp.asarray(m.cam_pos[cam], jnp.float32)
        self._cam_mat_local = jnp.asarray(cam_mat.reshape(3, 3), jnp.float32)
        self.fovy = float(m.cam_fovy[cam])
        d = config.depth
        self._rays = depth_lib.camera_rays(d.height, d.width, self.fovy)
        self._planes = scenes.static_planes(m, ("ground", "wall_left", "wall_right") if self.grid is None
                                            else ("wall_left", "wall_right"))  # fmt: skip

        r = config.robot
        self._default_q = jnp.asarray(robot.default_joint_targets(r))
        self._latency_substeps = randomize.max_latency_substeps(config.randomization, r)
        self._latency_frames = randomize.max_latency_frames(config.randomization, r)
        self._num_bodies = len(self._robot_bodies)

    # --- public API -------------------------------------------------------------------------------

    @property
    def action_size(self) -> int:
        return robot.NUM_JOINTS

    @property
    def observation_shapes(self) -> dict[str, tuple[int, ...]]:
        return {"proprio": (robot.PROPRIO_SIZE,), "depth": self.config.depth.shape}

    def reset(self, rng: jax.Array, density: jax.Array | float = 1.0) -> EnvState:
        """A new episode: fresh layout, terrain, robot parameters and spawn pose."""
        info, data = self._reset_world(rng, jnp.asarray(density, jnp.float32))
        frame = self._render_frame(data, info, info.rng)
        info = info.replace(frames=jnp.broadcast_to(frame, info.frames.shape))
        obs = self._observation(info)
        zero = jnp.float32(0.0)
        return EnvState(
            data=data, obs=obs, reward=zero, done=zero, truncated=zero, final_obs=obs,
            metrics={k: zero for k in METRIC_NAMES}, info=info,
        )  # fmt: skip

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        """One 20 ms control step: PD-tracked joint targets over the physics substeps, then reward,
        termination, metrics, automatic reset of finished episodes, and the next observation."""
        cfg, info = self.config, state.info
        rng, k_move, k_reset, k_noise = jax.random.split(info.rng, 4)
        targets = robot.action_to_targets(action, cfg.robot)
        layout = info.layout
        if self.scene.moving:
            layout = scenes.advance_obstacles(layout, k_move, info.episode.length, cfg.robot.ctrl_dt, self.scene)

        data = self._place_proxies(state.data, layout)
        model = self._episode_model(info)
        x_before = data.qpos[0]
        (data, ring), (tau_sq, touching) = jax.lax.scan(
            functools.partial(self._substep, model, info.params, targets),
            (data, info.sensor_ring), None, length=cfg.robot.n_substeps,
        )  # fmt: skip

        # Goals: collected when the base passes within reach; each counts once.
        base = data.qpos[:3]
        reach = jnp.linalg.norm(layout.goal_center[:, :2] - base[:2], axis=-1) < self.scene.goal_reach
        collected = reach & layout.goal_active
        layout = layout.replace(goal_active=layout.goal_active & ~collected)
        num_collected = jnp.sum(collected).astype(jnp.float32)

        colliding = jnp.any(touching)
        ep = info.episode
        stuck = jnp.where(colliding, ep.stuck + 1, 0)
        fell = self._fallen(data, layout)
        unstable = ~jnp.all(jnp.isfinite(data.qpos)) | ~jnp.all(jnp.isfinite(data.qvel))
        stuck_limit = cfg.termination.stuck_collision_steps
        terminated = fell | unstable | ((stuck >= stuck_limit) if stuck_limit > 0 else False)
        length = ep.length + 1
        truncated = (length >= cfg.termination.episode_length) & ~terminated
        done = terminated | truncated

        rw = cfg.reward
        forward_velocity = (data.qpos[0] - x_before) / cfg.robot.ctrl_dt
        energy = -jnp.mean(tau_sq) * cfg.robot.ctrl_dt
        reward = (
            rw.forward * forward_velocity
            + rw.energy * energy
            + rw.alive * (1.0 - terminated.astype(jnp.float32))
            + rw.sphere * num_collected
        )
        reward = jnp.where(unstable, 0.0, reward)

        ep = EpisodeStats(
            reward=ep.reward + reward, start_x=ep.start_x, collisions=ep.collisions + colliding,
            spheres=ep.spheres + num_collected, stuck=stuck, length=length,
        )  # fmt: skip
        metrics = {
            "return": ep.reward, "distance": base[0] - ep.start_x, "collisions": ep.collisions,
            "spheres": ep.spheres, "fell": (fell | unstable).astype(jnp.float32), "length": ep.length,
        }  # fmt: skip
        metrics = {k: jnp.asarray(v, jnp.float32) for k, v in metrics.items()}
        info = self._observe_proprio(info.replace(layout=layout, sensor_ring=ring, episode=ep), targets)
        # The finished episode's last observation reuses the previous depth stack: rendering it too
        # would double the depth cost for a value bootstrap that needs it once per 999 steps.
        final_obs = {"proprio": self._observation(info)["proprio"], "depth": state.obs["depth"]}

        # Automatic reset: every finished environment starts a new episode in a new world.
        reset_info, reset_data = self._reset_world(k_reset, info.density)
        info = info.replace(rng=rng)
        info = jax.tree.map(lambda a, b: jnp.where(done, a, b), reset_info, info)
        data = jax.tree.map(lambda a, b: jnp.where(done, a, b), reset_data, data)

        frame = self._render_frame(data, info, k_noise)
        pushed = depth_lib.push_frame(info.frames, frame)
        filled = jnp.broadcast_to(frame, info.frames.shape)
        info = info.replace(frames=jnp.where(done, filled, pushed))
        obs = self._observation(info)
        final_obs = jax.tree.map(lambda f, o: jnp.where(done, f, o), final_obs, obs)
        f32 = jnp.float32
        return EnvState(
            data=data, obs=obs, reward=reward.astype(f32), done=done.astype(f32),
            truncated=truncated.astype(f32), final_obs=final_obs, metrics=metrics, info=info,
        )  # fmt: skip

    def set_density(self, state: EnvState, density: float) -> EnvState:
        """Curriculum hook: obstacle density for the episodes that start from now on."""
        return state.replace(info=state.info.replace(density=jnp.full_like(state.info.density, density)))

    def render_depth(self, state: EnvState) -> jax.Array:
        """(H, W) planar depth in metres seen by one environment's camera now, before noise and
        normalisation (the same caster the observations use)."""
        cam_pos, cam_mat = self._camera_pose(state.data.qpos)
        return self._cast(state.info.layout, cam_pos, cam_mat)

    def hfield_fallback_mask(self, state: EnvState) -> jax.Array:
        """(H, W) bool: pixels of `render_depth(state)` whose heightfield walk ran out of
        `depth.hfield_steps` (they show the terrain's lowest plane); all False without terrain."""
        cam_pos, cam_mat = self._camera_pose(state.data.qpos)
        return self._cast(state.info.layout, cam_pos, cam_mat, depth_lib.hfield_fallback_mask)

    def depth_scene(self, layout: Layout) -> depth_lib.DepthScene:
        """World geometry the camera sees: obstacles, walls, ground or terrain, uncollected goals."""
        sc = self.scene
        half = jnp.broadcast_to(jnp.asarray(sc.pillar_half_size, jnp.float32), layout.box_center.shape)
        sphere_r = jnp.concatenate([
            jnp.full(layout.sphere_center.shape[:1], sc.sphere_radius, jnp.float32),
            jnp.full(layout.goal_center.shape[:1], sc.goal_radius, jnp.float32),
        ])  # fmt: skip
        hfield = None
        if self.grid is not None:
            hfield = depth_lib.HeightField(
                heights=layout.heights, center=jnp.asarray(self.grid.center, jnp.float32),
                half_size=jnp.asarray(self.grid.half_size, jnp.float32),
            )  # fmt: skip
        pos, mat, plane_half = self._planes
        return depth_lib.DepthScene(
            box_center=layout.box_center, box_half=half, box_active=layout.box_active,
            sphere_center=jnp.concatenate([layout.sphere_center, layout.goal_center]),
            sphere_radius=sphere_r,
            sphere_active=jnp.concatenate([layout.sphere_active, layout.goal_active]),
            plane_pos=jnp.asarray(pos), plane_mat=jnp.asarray(mat), plane_half=jnp.asarray(plane_half),
            hfield=hfield,
        )  # fmt: skip

    def to_mujoco(self, state: EnvState) -> tuple[mujoco.MjModel, mujoco.MjData]:
        """A plain MuJoCo model and data holding ONE environment's current scene (layout, terrain,
        goals, this episode's masses and friction, robot pose), for videos, the viewer and
        cross-checks. `state` must be unbatched (index a batch first)."""
        if np.ndim(state.reward) != 0:
            raise ValueError(f"to_mujoco takes one environment's state; got a batch of shape {np.shape(state.reward)}")
        m = self._full_model.__copy__()
        info = jax.device_get(state.info)
        layout, params = info.layout, info.params
        if self.grid is not None:
            m.hfield_data[:] = np.asarray(layout.heights, np.float64).ravel() / self.grid.max_height
        m.body_mass[self._robot_bodies] = self._full_model.body_mass[self._robot_bodies] * params.mass_scale
        m.body_inertia[self._robot_bodies] = (
            self._full_model.body_inertia[self._robot_bodies] * params.inertia_scale[:, None]
        )
        full_ground = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "ground")
        feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in robot.FOOT_GEOMS]
        m.geom_friction[[full_ground, *feet], 0] = params.friction
        d = mujoco.MjData(m)
        d.qpos[:] = np.asarray(state.data.qpos)
        d.qvel[:] = np.asarray(state.data.qvel)
        park = np.array([0.0, 0.0, scenes.PARK_Z])
        centers, active = (
            (layout.box_center, layout.box_active) if self.scene.obstacle == "pillar"
            else (layout.sphere_center, layout.sphere_active)
        )  # fmt: skip
        for i, mocap in enumerate(scenes.mocap_ids(m, "obstacle_")):
            d.mocap_pos[mocap] = centers[i] if active[i] else park
        for i, mocap in enumerate(scenes.mocap_ids(m, "goal_")):
            d.mocap_pos[mocap] = layout.goal_center[i] if layout.goal_active[i] else park
        mujoco.mj_forward(m, d)
        return m, d

    # --- internals --------------------------------------------------------------------------------

    def _reset_world(self, rng: jax.Array, density: jax.Array) -> tuple[EnvInfo, mjx.Data]:
        cfg = self.config
        k_layout, k_params, k_spawn, k_next = jax.random.split(rng, 4)
        layout = scenes.sample_layout(k_layout, self.scene, density, self.grid)
        params = randomize.sample_params(k_params, cfg.randomization, cfg.robot, self._num_bodies)
        xy = jax.random.uniform(k_spawn, (2,), minval=-cfg.robot.spawn_xy_range, maxval=cfg.robot.spawn_xy_range)
        ground = self._ground_height(layout, xy)
        qpos = jnp.concatenate([
            jnp.array([xy[0], xy[1], cfg.robot.spawn_height]) + jnp.array([0.0, 0.0, ground]),
            jnp.array([1.0, 0.0, 0.0, 0.0]), self._default_q,
        ])  # fmt: skip
        data = mjx.make_data(self.mjx_model).replace(qpos=qpos)
        data = self._place_proxies(data, layout)

        reading = self._sensors(data)
        ring = jnp.broadcast_to(reading, (self._latency_substeps + 1, SENSOR_SIZE))
        h = robot.PROPRIO_HISTORY
        d = cfg.depth
        episode = EpisodeStats(
            reward=jnp.float32(0), start_x=qpos[0], collisions=jnp.float32(0), spheres=jnp.float32(0),
            stuck=jnp.int32(0), length=jnp.int32(0),
        )  # fmt: skip
        info = EnvInfo(
            rng=k_next, density=density, layout=layout, params=params, sensor_ring=ring,
            seen_base=reading[16:19], imu=jnp.broadcast_to(reading[:4], (h, 4)),
            joint_angles=jnp.broadcast_to(reading[4:16], (h, robot.NUM_JOINTS)),
            last_action=jnp.broadcast_to(self._default_q, (h, robot.NUM_JOINTS)),
            displacement=jnp.zeros((h, 3)),
            frames=jnp.zeros((d.frames + self._latency_frames, d.height, d.width)), episode=episode,
        )  # fmt: skip
        return info, data

    def _episode_model(self, info: EnvInfo) -> mjx.Model:
        model = randomize.randomized_model(self.mjx_model, info.params, self._robot_bodies, self._friction_geoms)
        if self.grid is not None:
            model = model.tree_replace({"hfield_data": info.layout.heights.ravel() / self.grid.max_height})
        return model

    def _substep(self, model, params: PhysicsParams, targets, carry, _):
        data, ring = carry
        r = self.config.robot
        tau = robot.pd_torque(
            data.qpos[7:], data.qvel[6:], targets, params.kp, params.kd, params.motor_strength,
            params.motor_friction, r.torque_limit,
        )  # fmt: skip
        tau = jnp.clip(tau, -r.torque_limit, r.torque_limit)  # what the motor can deliver
        data = mjx.step(model, data.replace(ctrl=tau))
        ring = jnp.concatenate([self._sensors(data)[None], ring[:-1]])
        contact = data._impl.contact
        g1, g2 = contact.geom[:, 0], contact.geom[:, 1]
        body, obst = jnp.asarray(self._is_body_geom), jnp.asarray(self._is_obstacle_geom)
        pair = (body[g1] & obst[g2]) | (body[g2] & obst[g1])
        touching = jnp.any(pair & (g1 >= 0) & (contact.dist < 0))
        return (data, ring), (jnp.sum(tau**2), touching)

    def _sensors(self, data: mjx.Data) -> jax.Array:
        """(SENSOR_SIZE,) what the robot's sensors read now: roll, pitch, roll rate, pitch rate |
        joint angles (12) | base position (3) | yaw (heading, for the displacement block)."""
        rpy = robot.roll_pitch_yaw(data.qpos[3:7])
        gyro = data.qvel[3:5]  # free-joint angular velocity is in the body frame: the IMU's gyro
        return jnp.concatenate([rpy[:2], gyro, data.qpos[7:], data.qpos[:3], rpy[2:]])

    def _observe_proprio(self, info: EnvInfo, targets: jax.Array) -> EnvInfo:
        """Pushes this step's (delayed) readings and the targets just sent into the proprio history."""
        seen = info.sensor_ring[info.params.latency_substeps]  # sensor latency
        base, yaw = seen[16:19], seen[19]
        disp = robot.heading_frame(base - info.seen_base, yaw)

        def push(hist, x):
            return jnp.concatenate([x[None], hist[:-1]])

        return info.replace(
            seen_base=base, imu=push(info.imu, seen[:4]), joint_angles=push(info.joint_angles, seen[4:16]),
            last_action=push(info.last_action, targets), displacement=push(info.displacement, disp),
        )  # fmt: skip

    def _observation(self, info: EnvInfo) -> Obs:
        proprio = jnp.concatenate([
            info.imu.ravel(), info.last_action.ravel(), info.joint_angles.ravel(), info.displacement.ravel(),
        ])  # fmt: skip
        d = self.config.depth
        depth = jax.lax.dynamic_slice_in_dim(info.frames, info.params.latency_frames, d.frames, axis=0)
        return {"proprio": proprio, "depth": depth}

    def _camera_pose(self, qpos: jax.Array) -> tuple[jax.Array, jax.Array]:
        """World position (3,) and orientation (3, 3) of the depth camera, from the trunk's free joint."""
        trunk_mat = quat_to_mat(qpos[3:7])
        return qpos[:3] + trunk_mat @ self._cam_pos_local, trunk_mat @ self._cam_mat_local

    def _cast(self, layout: Layout, cam_pos: jax.Array, cam_mat: jax.Array, caster=depth_lib.render_depth) -> jax.Array:
        d = self.config.depth
        # Terrain heights are generated in [0, max_height]: static bounds spare a reduction per frame.
        bounds = (0.0, self.grid.max_height) if self.grid is not None else None
        return caster(
            self.depth_scene(layout), cam_pos, cam_mat, self._rays, d.near, d.far,
            max_boxes=d.max_boxes, max_spheres=d.max_spheres, hfield_steps=d.hfield_steps, hfield_bounds=bounds,
        )  # fmt: skip

    def _render_frame(self, data: mjx.Data, info: EnvInfo, rng: jax.Array) -> jax.Array:
        """(H, W) next observation frame: cast, salt noise, normalise (zeros when depth is off)."""
        d = self.config.depth
        if not d.enabled:
            return jnp.zeros((d.height, d.width))
        cam_pos, cam_mat = self._camera_pose(data.qpos)
        metres = self._cast(info.layout, cam_pos, cam_mat)
        noisy = depth_lib.salt_noise(rng, metres, d.far, d.noise_min_pixels, d.noise_max_pixels)
        return depth_lib.normalize_depth(noisy)

    def _place_proxies(self, data: mjx.Data, layout: Layout) -> mjx.Data:
        if not len(self._proxy_mocap):
            return data
        centers, _ = scenes.nearest_obstacles(layout, data.qpos[:2], self.scene, len(self._proxy_mocap))
        return data.replace(mocap_pos=data.mocap_pos.at[self._proxy_mocap].set(centers))

    def _ground_height(self, layout: Layout, xy: jax.Array) -> jax.Array:
        if self.grid is None:
            return jnp.float32(0.0)
        return terrain.height_at(layout.heights, self.grid, xy)

    def _fallen(self, data: mjx.Data, layout: Layout) -> jax.Array:
        t = self.config.termination
        up_z = quat_to_mat(data.qpos[3:7])[2, 2]
        height = data.qpos[2] - self._ground_height(layout, data.qpos[:2])
        return (up_z < t.min_up_z) | (height < t.min_base_height)


def quat_to_mat(quat: jax.Array) -> jax.Array:
    """(4,) unit quaternion (w, x, y, z) -> (3, 3) rotation matrix."""
    w, x, y, z = quat / jnp.linalg.norm(quat)
    return jnp.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


# --- the task families -----------------------------------------------------------------------------


class ThinObstacles(QuadrupedEnv):
    """Thin Obstacles & Goals: flat ground, thin pillars in a walled corridor, goal spheres."""

    scene_name = "thin"


class RuggedObstacles(QuadrupedEnv):
    """thin's pillars and goals on rugged heightfield ground (at most 5 cm)."""

    scene_name = "rugged"


class SphereObstacles(QuadrupedEnv):
    """Sphere Obstacles & Goals: solid spheres shaped like the goal spheres."""

    scene_name = "sphere"


class FlatGround(QuadrupedEnv):
    """No obstacles, no goals: blind-walking sanity task."""

    scene_name = "flat"


class MovingObstacles(QuadrupedEnv):
    """thin, with pillars that move during the episode."""

    scene_name = "moving"


ENVS: dict[str, type[QuadrupedEnv]] = {
    cls.scene_name: cls for cls in (ThinObstacles, RuggedObstacles, SphereObstacles, FlatGround, MovingObstacles)
}
assert set(ENVS) == set(SCENES)


def with_scene_env(scene_name: str) -> EnvConfig:
    from mjx_quad.config import RunConfig

    return with_scene(RunConfig(), scene_name).env


def make_env(name: str, config: EnvConfig | None = None) -> QuadrupedEnv:
    """The environment `name` (thin, rugged, sphere, flat, moving); `config` defaults to that scene's."""
    if name not in ENVS:
        raise ValueError(f"unknown env {name!r}; valid: {', '.join(ENVS)}")
    if config is not None and config.scene_name != name:
        raise ValueError(f"make_env({name!r}) got a config for scene {config.scene_name!r}")
    return ENVS[name](config)
