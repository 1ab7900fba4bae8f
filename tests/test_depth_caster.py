"""The JAX depth caster against an independent reference: MuJoCo's own CPU ray casting.

Every scene is built as a MuJoCo model; the reference casts the very same pixel rays with
``mj_multiRay`` (cross-checked against ``mj_ray``), and the JAX scene is read off ``MjData``
(geom_xpos, geom_xmat, geom_size), the cameras off ``cam_xpos`` / ``cam_xmat``.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_quad.envs import depth as D

NEAR, FAR, FOVY = 0.3, 10.0, 60.0
RES = 32
RAYS = D.camera_rays(RES, RES, FOVY)
K_BOX, K_SPH = 16, 8

# --- MuJoCo scene construction -------------------------------------------------------------------


def _rot(yaw, pitch, roll):
    cy, sy, cp, sp, cr, sr = (
        np.cos(yaw),
        np.sin(yaw),
        np.cos(pitch),
        np.sin(pitch),
        np.cos(roll),
        np.sin(roll),
    )
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def _camera_xml(rng, n, x_range, y_range, yaws):
    """Cameras looking along body +x (camera x = -body y, camera y = body z), random small pitch/roll."""
    out = []
    for k in range(n):
        body = _rot(yaws[k], rng.uniform(-0.15, 0.2), rng.uniform(-0.05, 0.05))
        xax, yax = -body[:, 1], body[:, 2]
        pos = (rng.uniform(*x_range), rng.uniform(*y_range), rng.uniform(0.25, 0.45))
        out.append(
            f'<camera name="c{k}" pos="{pos[0]} {pos[1]} {pos[2]}" '
            f'xyaxes="{" ".join(map(str, xax))} {" ".join(map(str, yax))}"/>'
        )
    return "\n".join(out)


def _pillar_xml(rng, nb=40, ns=20, ncam=8):
    geoms = ['<geom name="ground" type="plane" size="0 0 0.1" rgba="0.5 0.5 0.5 1"/>']
    # finite one-sided walls at y = +/-3.1 facing inwards (local x = world x, local y = height)
    geoms.append(
        '<geom name="wall_l" type="plane" pos="14 3.1 0.7" zaxis="0 -1 0" size="15 0.7 0.1" rgba="1 0 0 1"/>'
    )
    geoms.append(
        '<geom name="wall_r" type="plane" pos="14 -3.1 0.7" zaxis="0 1 0" size="15 0.7 0.1" rgba="0 1 0 1"/>'
    )
    # a panel facing away from every camera: one-sided, so invisible from the front
    geoms.append(
        '<geom name="back" type="plane" pos="9 0.5 0.5" zaxis="1 0 0" size="0.5 1 0.1" rgba="0 0 1 1"/>'
    )
    for i in range(nb):
        hz = rng.uniform(0.5, 0.8) if i % 4 else rng.uniform(0.08, 0.2)  # some low boxes show their tops
        hxy = rng.uniform(0.12, 0.25, size=2)
        x, y = rng.uniform(1.2, 14.0), rng.uniform(-2.8, 2.8)
        z = hz if i % 7 else hz + rng.uniform(0.2, 0.5)  # a few float, showing their bottoms
        geoms.append(
            f'<geom name="b{i}" type="box" pos="{x} {y} {z}" size="{hxy[0]} {hxy[1]} {hz}" rgba="1 1 0 1"/>'
        )
    for i in range(ns):
        x, y, z = rng.uniform(1.0, 14.0), rng.uniform(-2.2, 2.2), rng.uniform(0.2, 0.8)
        geoms.append(
            f'<geom name="s{i}" type="sphere" pos="{x} {y} {z}" size="{rng.uniform(0.15, 0.25)}" '
            'rgba="0 1 1 1"/>'
        )
    yaws = list(rng.uniform(-0.5, 0.5, size=ncam - 2)) + [1.3, -1.35]  # two look at the walls
    cams = _camera_xml(rng, ncam, (-0.5, 2.0), (-1.5, 1.5), yaws)
    return f"<mujoco><worldbody>{''.join(geoms)}{cams}</worldbody></mujoco>"


HF_NROW, HF_NCOL, HF_CELL, HF_MAX = 40, 60, 0.12, 0.05
HF_HX, HF_HY = (HF_NCOL - 1) * HF_CELL / 2, (HF_NROW - 1) * HF_CELL / 2
HF_X = HF_HX - 0.6  # field spans x in [-0.6, 6.48], y in [-2.34, 2.34]


def _hfield_heights(rng):
    blocks = rng.uniform(0.0, HF_MAX, size=((HF_NROW + 1) // 2, (HF_NCOL + 1) // 2))
    h = np.kron(blocks, np.ones((2, 2)))[:HF_NROW, :HF_NCOL]
    h[0, :] = h[-1, :] = 0.0
    h[:, 0] = h[:, -1] = 0.0
    return h


def _hfield_xml(rng, nb=8, ncam=8):
    geoms = [
        f'<geom name="terrain" type="hfield" hfield="hf" pos="{HF_X} 0 0" rgba="0.6 0.4 0.2 1"/>',
        '<geom name="ground" type="plane" size="0 0 0.1" rgba="0.5 0.5 0.5 1"/>',
    ]
    for i in range(nb):
        x, y = rng.uniform(1.5, 6.0), rng.uniform(-2.0, 2.0)
        geoms.append(f'<geom name="b{i}" type="box" pos="{x} {y} 0.7" size="0.18 0.18 0.7" rgba="1 1 0 1"/>')
    # mostly forward; three look sideways / back so the walk also runs along y and towards -x, -y
    yaws = list(rng.uniform(-0.5, 0.5, size=ncam - 3)) + [1.9, -2.3, 3.0]
    cams = _camera_xml(rng, ncam, (0.0, 3.0), (-1.0, 1.0), yaws)
    return (
        f'<mujoco><asset><hfield name="hf" nrow="{HF_NROW}" ncol="{HF_NCOL}" '
        f'size="{HF_HX} {HF_HY} {HF_MAX} 0.05"/>'
        f"</asset><worldbody>{''.join(geoms)}{cams}</worldbody></mujoco>"
    )


def _scene_from_mujoco(m, d, heights=None):
    """DepthScene read off the compiled model; alpha-0 geoms (mj_ray skips them) become inactive."""
    boxes = np.flatnonzero(m.geom_type == mujoco.mjtGeom.mjGEOM_BOX)
    spheres = np.flatnonzero(m.geom_type == mujoco.mjtGeom.mjGEOM_SPHERE)
    planes = np.flatnonzero(m.geom_type == mujoco.mjtGeom.mjGEOM_PLANE)
    hfields = np.flatnonzero(m.geom_type == mujoco.mjtGeom.mjGEOM_HFIELD)
    visible = m.geom_rgba[:, 3] > 0
    f32 = functools.partial(jnp.asarray, dtype=jnp.float32)
    hf = None
    if len(hfields):
        g = hfields[0]
        hid = m.geom_dataid[g]
        hf = D.HeightField(f32(heights), f32(d.geom_xpos[g]), f32(m.hfield_size[hid, :2]))
    return D.DepthScene(
        box_center=f32(d.geom_xpos[boxes]),
        box_half=f32(m.geom_size[boxes]),
        box_active=jnp.asarray(visible[boxes]),
        sphere_center=f32(d.geom_xpos[spheres]),
        sphere_radius=f32(m.geom_size[spheres, 0]),
        sphere_active=jnp.asarray(visible[spheres]),
        plane_pos=f32(d.geom_xpos[planes]),
        plane_mat=f32(d.geom_xmat[planes].reshape(-1, 3, 3)),
        plane_half=f32(m.geom_size[planes, :2]),
        hfield=hf,
    )


def _reference(m, d, rays=RAYS):
    """mj_multiRay depth for every camera: (ncam, H, W) planar depth (miss -> far, clipped), hit mask."""
    r = np.asarray(rays, np.float64).reshape(-1, 3)
    n = r.shape[0]
    out, hits = [], []
    for k in range(m.ncam):
        vec = r @ d.cam_xmat[k].reshape(3, 3).T  # camera-frame z = -1, so dist is planar depth
        geomid = np.zeros(n, np.int32)
        dist = np.zeros(n, np.float64)
        mujoco.mj_multiRay(m, d, d.cam_xpos[k].copy(), vec.ravel(), None, 1, -1, geomid, dist, None, n, 1e10)
        hit = dist >= 0
        out.append(np.clip(np.where(hit, dist, FAR), NEAR, FAR).reshape(rays.shape[:2]))
        hits.append((hit & (dist < FAR)).reshape(rays.shape[:2]))
    return np.stack(out), np.stack(hits)


def _edge_mask(ref, hit):
    """Pixels whose 3x3 neighbourhood in the reference jumps by > 5 cm or mixes hit and miss."""
    win = np.lib.stride_tricks.sliding_window_view(
        np.pad(ref, ((0, 0), (1, 1), (1, 1)), mode="edge"), (3, 3), axis=(1, 2)
    )
    hwin = np.lib.stride_tricks.sliding_window_view(
        np.pad(hit, ((0, 0), (1, 1), (1, 1)), mode="edge"), (3, 3), axis=(1, 2)
    )
    jump = win.max(axis=(-1, -2)) - win.min(axis=(-1, -2)) > 0.05
    mixed = hwin.any(axis=(-1, -2)) & ~hwin.all(axis=(-1, -2))
    return jump | mixed


def _compare(ours, ref, hit):
    """Assert the acceptance criteria against the mj_multiRay reference."""
    ours = np.asarray(ours, np.float64)
    edge = _edge_mask(ref, hit)
    err = np.abs(ours - ref)
    ours_hit = ours < FAR - 1e-4
    # identical hit/miss masks and < 1 mm everywhere away from silhouette edges
    assert not np.any((ours_hit != hit) & ~edge), "hit/miss mismatch away from edges"
    assert err[~edge].max() < 1e-3, err[~edge].max()
    # pixels both call hits: < 1 mm unless it is an edge pixel (there a grazing ray may pick another object)
    both = ours_hit & hit
    assert err[both & ~edge].max(initial=0.0) < 1e-3
    # stronger than the criteria above: over ALL pixels, edges included, at most 0.1 % are off by > 1 mm
    # (observed: none; the worst pixel is ~1e-5 m off), so the broad edge mask hides nothing
    bad = err > 1e-3
    assert bad.sum() <= bad.size // 1000, f"{bad.sum()} pixels off by > 1 mm (all at edges)"


# --- jitted renderers (module level: compiled once) ----------------------------------------------

_CAMS = (None, 0, 0, None, None, None)  # one shared scene, a batch of cameras


def _batched(**kw):
    return jax.jit(jax.vmap(functools.partial(D.render_depth, **kw), in_axes=_CAMS), static_argnums=(4, 5))


render_exact = _batched()
render_culled = _batched(max_boxes=K_BOX, max_spheres=K_SPH)
count_batch = jax.jit(jax.vmap(D.frustum_count, in_axes=(None, 0, 0, None, None)), static_argnums=4)
masks_batch = jax.jit(jax.vmap(D.frustum_masks, in_axes=(None, 0, 0, None, None)), static_argnums=4)
render_one = jax.jit(
    D.render_depth,
    static_argnums=(4, 5),
    static_argnames=("max_boxes", "max_spheres", "hfield_steps", "hfield_bounds", "hfield_unroll"),
)
# one scene per camera differing only in which objects are active
_PER_CAM_ACTIVE = D.DepthScene(*([None] * 2 + [0] + [None] * 2 + [0] + [None] * 4))
render_masked = jax.jit(
    jax.vmap(D.render_depth, in_axes=(_PER_CAM_ACTIVE, 0, 0, None, None, None)), static_argnums=(4, 5)
)


# --- fixtures --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pillars():
    rng = np.random.default_rng(1234)
    m = mujoco.MjModel.from_xml_string(_pillar_xml(rng))
    # a quarter of the obstacles are invisible (alpha 0): mj_ray skips them, the caster must too
    obstacles = np.flatnonzero(
        np.isin(m.geom_type, [mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_SPHERE])
    )
    m.geom_rgba[rng.choice(obstacles, size=len(obstacles) // 4, replace=False), 3] = 0.0
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    ref, hit = _reference(m, d)
    scene = _scene_from_mujoco(m, d)
    cams = (jnp.asarray(d.cam_xpos, jnp.float32), jnp.asarray(d.cam_xmat.reshape(-1, 3, 3), jnp.float32))
    return dict(m=m, d=d, ref=ref, hit=hit, scene=scene, cams=cams)


@pytest.fixture(scope="module")
def terrain():
    rng = np.random.default_rng(99)
    heights = _hfield_heights(rng)
    m = mujoco.MjModel.from_xml_string(_hfield_xml(rng))
    m.hfield_data[:] = (heights / m.hfield_size[0, 2]).ravel()  # MuJoCo: z = data[r*ncol + c] * size[2]
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    ref, hit = _reference(m, d)
    scene = _scene_from_mujoco(m, d, heights)
    cams = (jnp.asarray(d.cam_xpos, jnp.float32), jnp.asarray(d.cam_xmat.reshape(-1, 3, 3), jnp.float32))
    return dict(m=m, d=d, ref=ref, hit=hit, scene=scene, cams=cams, heights=heights)


# --- tests -----------------------------------------------------------------------------------------


def test_camera_rays_pixel_convention():
    h, w = 4, 6
    rays = np.asarray(D.camera_rays(h, w, 90.0))
    f = (h / 2) / np.tan(np.radians(45.0))
    assert rays.shape == (h, w, 3) and rays.dtype == np.float32
    np.testing.assert_allclose(rays[..., 2], -1.0)
    np.testing.assert_allclose(rays[0, 0], [(0.5 - w / 2) / f, -(0.5 - h / 2) / f, -1.0], rtol=1e-6)
    np.testing.assert_allclose(
        rays[h - 1, w - 1], [(w - 0.5 - w / 2) / f, -(h - 0.5 - h / 2) / f, -1.0], rtol=1e-6
    )
    assert rays[0, 0, 0] < 0 < rays[0, 0, 1]  # row 0 is the top, column 0 the left


def test_reference_multiray_matches_mj_ray(pillars, terrain):
    """The reference itself: mj_multiRay (with its bounding-angle culling) == per-ray mj_ray."""
    r = np.asarray(RAYS, np.float64).reshape(-1, 3)
    sample = np.random.default_rng(0).choice(r.shape[0], size=150, replace=False)
    for case in (pillars, terrain):
        m, d = case["m"], case["d"]
        for k in (0, m.ncam - 1):
            vec = r[sample] @ d.cam_xmat[k].reshape(3, 3).T
            single = np.array([mujoco.mj_ray(m, d, d.cam_xpos[k], v, None, 1, -1, None) for v in vec])
            single = np.clip(np.where(single >= 0, single, FAR), NEAR, FAR)
            np.testing.assert_allclose(single, case["ref"][k].reshape(-1)[sample], atol=1e-9)


def test_pillars_exact_vs_mujoco(pillars):
    ours = render_exact(pillars["scene"], *pillars["cams"], RAYS, NEAR, FAR)
    _compare(ours, pillars["ref"], pillars["hit"])
    hit = pillars["hit"]
    assert hit.mean() > 0.5 and (~hit).sum() > 0  # the scene exercises hits and misses


def test_scene_sees_every_primitive(pillars):
    """Sanity of the fixture: walls, ground, boxes and spheres all appear in the reference images."""
    m, d = pillars["m"], pillars["d"]
    r = np.asarray(RAYS, np.float64).reshape(-1, 3)
    seen = set()
    for k in range(m.ncam):
        geomid = np.zeros(r.shape[0], np.int32)
        dist = np.zeros(r.shape[0])
        mujoco.mj_multiRay(
            m,
            d,
            d.cam_xpos[k].copy(),
            (r @ d.cam_xmat[k].reshape(3, 3).T).ravel(),
            None,
            1,
            -1,
            geomid,
            dist,
            None,
            r.shape[0],
            1e10,
        )
        seen |= {int(m.geom_type[g]) for g in geomid[geomid >= 0]}
        seen |= {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in geomid[geomid >= 0]}
    assert {int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_SPHERE)} <= seen
    assert {"ground", "wall_l", "wall_r"} <= seen and "back" not in seen


def test_culling_matches_when_few_objects_in_frustum(pillars):
    scene, (pos, mat) = pillars["scene"], pillars["cams"]
    exact = np.asarray(render_exact(scene, pos, mat, RAYS, NEAR, FAR))
    culled = np.asarray(render_culled(scene, pos, mat, RAYS, NEAR, FAR))
    nb, ns = (np.asarray(x) for x in count_batch(scene, pos, mat, RAYS, FAR))
    fits = (nb <= K_BOX) & (ns <= K_SPH)
    assert fits.any() and (~fits).any(), (nb, ns)  # both regimes are exercised
    np.testing.assert_allclose(culled[fits], exact[fits], atol=1e-6)
    # over budget only the K nearest are drawn: a subset of the objects, so never nearer than exact
    assert np.all(culled[~fits] >= exact[~fits] - 1e-6)
    # the frustum test is conservative: every object that any pixel of the exact render hits passes it
    bm, sm = masks_batch(scene, pos, mat, RAYS, FAR)
    assert not np.any(np.asarray(bm) & ~np.asarray(scene.box_active))  # inactive objects never pass
    only = scene._replace(box_active=bm, sphere_active=sm)
    np.testing.assert_allclose(render_masked(only, pos, mat, RAYS, NEAR, FAR), exact, atol=2e-5)


def test_culling_never_picks_inactive_or_outside(pillars):
    """K larger than the survivors: dummies pad the selection and the render stays exact."""
    scene, (pos, mat) = pillars["scene"], pillars["cams"]
    k = 2
    # keep only two visible boxes and no spheres; every other box is inactive or behind the camera
    active = np.zeros(scene.box_active.shape, bool)
    nb, _ = (np.asarray(x) for x in masks_batch(scene, pos[:1], mat[:1], RAYS, FAR))
    active[np.flatnonzero(nb[0])[:2]] = True
    s = scene._replace(box_active=jnp.asarray(active), sphere_active=jnp.zeros_like(scene.sphere_active))
    exact = np.asarray(render_one(s, pos[0], mat[0], RAYS, NEAR, FAR))
    assert np.any(exact < FAR - 1.0)  # the two boxes are seen
    culled = render_one(s, pos[0], mat[0], RAYS, NEAR, FAR, max_boxes=k + 3, max_spheres=1)
    np.testing.assert_allclose(culled, exact, atol=2e-5)
    culled = render_one(s, pos[0], mat[0], RAYS, NEAR, FAR, max_boxes=k, max_spheres=0)
    np.testing.assert_allclose(culled, exact, atol=2e-5)


def test_batched_scenes_vmap(pillars):
    """The documented vmap: a batch of scenes and cameras, static kwargs bound by partial."""
    scene, (pos, mat) = pillars["scene"], pillars["cams"]
    b = 3
    scenes = jax.tree.map(lambda x: jnp.stack([x] * b), scene)
    f = jax.jit(
        jax.vmap(
            functools.partial(D.render_depth, max_boxes=K_BOX, max_spheres=K_SPH),
            in_axes=(0, 0, 0, None, None, None),
        )
    )
    out = f(scenes, pos[:b], mat[:b], RAYS, NEAR, FAR)
    assert out.shape == (b, RES, RES) and out.dtype == jnp.float32
    ref = render_culled(scene, pos[:b], mat[:b], RAYS, NEAR, FAR)
    np.testing.assert_allclose(out, ref, atol=1e-6)


def test_zero_size_object_arrays(pillars):
    scene, (pos, mat) = pillars["scene"], pillars["cams"]
    e3, e1 = jnp.zeros((0, 3)), jnp.zeros((0,))
    no_boxes = scene._replace(box_center=e3, box_half=e3, box_active=e1.astype(bool))
    no_spheres = scene._replace(sphere_center=e3, sphere_radius=e1, sphere_active=e1.astype(bool))
    for f in (render_exact, _batched(max_boxes=4, max_spheres=4)):
        np.testing.assert_allclose(
            f(no_boxes, pos, mat, RAYS, NEAR, FAR),
            f(scene._replace(box_active=jnp.zeros_like(scene.box_active)), pos, mat, RAYS, NEAR, FAR),
            atol=1e-6,
        )
        np.testing.assert_allclose(
            f(no_spheres, pos, mat, RAYS, NEAR, FAR),
            f(scene._replace(sphere_active=jnp.zeros_like(scene.sphere_active)), pos, mat, RAYS, NEAR, FAR),
            atol=1e-6,
        )
        empty = no_boxes._replace(
            sphere_center=e3,
            sphere_radius=e1,
            sphere_active=e1.astype(bool),
            plane_pos=e3,
            plane_mat=jnp.zeros((0, 3, 3)),
            plane_half=jnp.zeros((0, 2)),
        )
        np.testing.assert_array_equal(f(empty, pos, mat, RAYS, NEAR, FAR), FAR)
    assert tuple(int(x) for x in D.frustum_count(empty, pos[0], mat[0], RAYS, FAR)) == (0, 0)


def test_near_clip_keeps_occluders(pillars):
    """near clips values, it does not cut geometry: a box 0.1 m in front of the lens reads near."""
    scene, (pos, mat) = pillars["scene"], pillars["cams"]
    p, r = np.asarray(pos[0]), np.asarray(mat[0])
    box_c = p - 0.15 * r[:, 2]  # 0.15 m in front along the view axis
    s = scene._replace(
        box_center=jnp.concatenate([scene.box_center, jnp.asarray(box_c[None], jnp.float32)]),
        box_half=jnp.concatenate([scene.box_half, jnp.full((1, 3), 0.05)]),
        box_active=jnp.concatenate([scene.box_active, jnp.ones((1,), bool)]),
    )
    for kw in ({}, dict(max_boxes=3)):
        out = np.asarray(render_one(s, pos[0], mat[0], RAYS, NEAR, FAR, **kw))
        assert out[RES // 2, RES // 2] == pytest.approx(NEAR)


# heightfield: steps from the documented bound (camera >= 0.25 m above the field's lowest point)
HF_STEPS = D.hfield_step_bound(RAYS, 0.25, HF_MAX, FAR, HF_CELL)
HF_FEW = 2
render_hf = _batched(hfield_steps=HF_STEPS)  # default: all steps as one (rays, steps) min-reduction
render_hf_loop = _batched(hfield_steps=HF_STEPS, hfield_unroll=1)  # lax.fori_loop form
render_hf_bounded = _batched(hfield_steps=HF_STEPS, hfield_bounds=(0.0, HF_MAX))
render_hf_few = _batched(hfield_steps=HF_FEW)
render_hf_few_loop = _batched(hfield_steps=HF_FEW, hfield_unroll=1)
fallback_few = jax.jit(
    jax.vmap(functools.partial(D.hfield_fallback_mask, hfield_steps=HF_FEW), in_axes=_CAMS),
    static_argnums=(4, 5),
)
fallback_hf = jax.jit(
    jax.vmap(functools.partial(D.hfield_fallback_mask, hfield_steps=HF_STEPS), in_axes=_CAMS),
    static_argnums=(4, 5),
)


def test_hfield_step_bound_example():
    # the docstring's example: 64x64, 60 deg, camera 0.3 m above, 5 cm relief, far 10 m, 0.12 m cells
    assert D.hfield_step_bound(D.camera_rays(64, 64, 60.0), 0.3, 0.05, 10.0, 0.12) == 19
    assert D.hfield_step_bound(D.camera_rays(64, 64, 60.0), 0.3, 0.10, 10.0, 0.12) == 37
    assert 20 <= HF_STEPS <= 26


def test_hfield_exact_vs_mujoco(terrain):
    scene, (pos, mat) = terrain["scene"], terrain["cams"]
    assert float(pos[:, 2].min()) >= 0.25
    ours = render_hf(scene, pos, mat, RAYS, NEAR, FAR)
    assert not np.any(fallback_hf(scene, pos, mat, RAYS, NEAR, FAR))
    _compare(ours, terrain["ref"], terrain["hit"])
    # the terrain is really seen (not just the plane beneath): some depths differ from the flat ground
    flat = render_exact(scene._replace(hfield=None), pos, mat, RAYS, NEAR, FAR)
    assert np.mean(np.abs(np.asarray(ours) - np.asarray(flat)) > 1e-3) > 0.1
    # the fori_loop form gives the same image; so do static (looser) hfield_bounds
    np.testing.assert_allclose(render_hf_loop(scene, pos, mat, RAYS, NEAR, FAR), ours, atol=2e-5)
    assert terrain["heights"].max() <= HF_MAX
    np.testing.assert_allclose(render_hf_bounded(scene, pos, mat, RAYS, NEAR, FAR), ours, atol=2e-5)


def test_hfield_too_few_steps_falls_back_to_min_plane(terrain):
    """Documented behaviour when the walk runs out: z = min-height plane hit, never nearer than truth."""
    scene, (pos, mat) = terrain["scene"], terrain["cams"]
    ref, hit = terrain["ref"], terrain["hit"]
    # without the ground plane (at z = 0 = the fallback plane here), so the fallback shows by itself
    e3 = jnp.zeros((0, 3))
    bare = scene._replace(plane_pos=e3, plane_mat=jnp.zeros((0, 3, 3)), plane_half=jnp.zeros((0, 2)))
    ours = np.asarray(render_hf_few(bare, pos, mat, RAYS, NEAR, FAR), np.float64)
    unresolved = np.asarray(fallback_few(bare, pos, mat, RAYS, NEAR, FAR))
    assert 20 <= unresolved.sum() < 0.9 * unresolved.size, unresolved.sum()  # counted: some ran out, not all
    np.testing.assert_allclose(render_hf_few_loop(bare, pos, mat, RAYS, NEAR, FAR), ours, atol=2e-5)
    # resolved pixels stay exact (the reference also has the ground plane: compare where we hit)
    ok = ~unresolved & (ours < FAR)
    assert ok.sum() > 0.3 * ok.size
    assert np.sum(np.abs(ours - ref)[ok] > 1e-3) <= ok.size // 1000
    assert np.abs(ours - ref)[ok & ~_edge_mask(ref, hit)].max() < 1e-3
    # unresolved pixels: min(obstacles, hit of the plane z = center.z + min(heights) inside the footprint)
    boxes_only = np.asarray(render_exact(bare._replace(hfield=None), pos, mat, RAYS, NEAR, FAR), np.float64)
    r = np.asarray(RAYS, np.float64).reshape(-1, 3)
    hf = scene.hfield
    lo = np.asarray(hf.center[:2] - hf.half_size, np.float64)
    hi = np.asarray(hf.center[:2] + hf.half_size, np.float64)
    hmin = float(terrain["heights"].min())
    n_plane = 0
    for k in range(pos.shape[0]):
        o = np.asarray(pos[k], np.float64)
        v = r @ np.asarray(mat[k], np.float64).T
        t = (hmin + float(hf.center[2]) - o[2]) / np.minimum(v[:, 2], -1e-12)
        xy = o[:2] + t[:, None] * v[:, :2]
        t = np.where((v[:, 2] < 0) & (t >= 0) & np.all((xy >= lo) & (xy <= hi), axis=1), t, np.inf)
        expect = np.minimum(np.clip(t, NEAR, FAR).reshape(RES, RES), boxes_only[k])
        u = unresolved[k]
        np.testing.assert_allclose(ours[k][u], expect[u], atol=1e-4)
        assert np.all(ours[k][u] >= ref[k][u] - 1e-4)  # an upper bound of the true depth
        # ... too far by at most the relief crossed along the ray, (hmax - hmin) / |v_z|, where the plane
        # point lies in the footprint; elsewhere the walk invents no hit (a miss, or what lies behind)
        slack = (HF_MAX / np.abs(v[:, 2])).reshape(RES, RES)
        on = u & np.isfinite(t).reshape(RES, RES)
        assert np.all(ours[k][on] - ref[k][on] <= slack[on] + 1e-4)
        n_plane += on.sum()
    assert n_plane > 0  # the plane fallback itself was exercised


_salt = jax.jit(D.salt_noise, static_argnums=(2, 3, 4))


def test_salt_noise_counts():
    frames = jnp.ones((64, 24, 24), jnp.float32)
    out = np.asarray(_salt(jax.random.PRNGKey(0), frames, FAR, 3, 30))
    counts = (out == FAR).sum(axis=(1, 2))
    assert counts.min() >= 3 and counts.max() <= 30 and len(np.unique(counts)) > 5
    assert np.all((out == FAR) | (out == 1.0))
    exact = np.asarray(_salt(jax.random.PRNGKey(1), frames, FAR, 5, 5))
    np.testing.assert_array_equal((exact == FAR).sum(axis=(1, 2)), 5)
    single = np.asarray(_salt(jax.random.PRNGKey(2), frames[0], FAR, 3, 30))
    assert single.shape == (24, 24) and 3 <= (single == FAR).sum() <= 30
    jitted = jax.jit(jax.vmap(D.salt_noise, in_axes=(0, 0, None)))
    out = np.asarray(jitted(jax.random.split(jax.random.PRNGKey(3), 4), frames[:4], FAR))
    assert np.all(((out == FAR).sum(axis=(1, 2)) >= 3) & ((out == FAR).sum(axis=(1, 2)) <= 30))


def test_normalize_depth_values():
    d = jnp.array([0.3, 1.0, np.e - 1.0, np.exp(1.5625) - 1.0, 10.0], jnp.float32)
    # sqrt(ln 1.3) = 0.512215, sqrt(ln 2) = 0.832555, sqrt(ln e) = 1, 1.25, sqrt(ln 11) = 1.548514
    expect = [
        (0.512215 - 1.25) / 0.425,
        (0.832555 - 1.25) / 0.425,
        (1.0 - 1.25) / 0.425,
        0.0,
        (1.548514 - 1.25) / 0.425,
    ]
    np.testing.assert_allclose(D.normalize_depth(d), expect, atol=2e-6)


def test_push_frame_order():
    stack = jnp.stack([jnp.full((2, 3), float(i)) for i in range(4)])  # newest (0) first
    out = np.asarray(D.push_frame(stack, jnp.full((2, 3), 9.0)))
    assert out.shape == (4, 2, 3)
    np.testing.assert_array_equal(out[:, 0, 0], [9.0, 0.0, 1.0, 2.0])
    batched = D.push_frame(jnp.stack([stack] * 5), jnp.full((5, 2, 3), 7.0))
    np.testing.assert_array_equal(np.asarray(batched)[:, :, 0, 0], [[7.0, 0.0, 1.0, 2.0]] * 5)
