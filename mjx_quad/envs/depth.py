"""Batched ray-cast depth camera in pure JAX, exact against MuJoCo's CPU ray caster (``mj_ray``).

One call renders one camera of one environment; ``jax.vmap`` batches environments::

    render = functools.partial(render_depth, max_boxes=24, max_spheres=24, hfield_steps=32)
    depth = jax.vmap(render, in_axes=(0, 0, 0, None, None, None))(scenes, cam_pos, cam_mat, rays, 0.3, 10.0)

(A terrain shared by all environments need not be copied per environment: give ``in_axes`` a
``DepthScene`` prefix whose ``hfield`` entry is ``HeightField(None, None, None)``.)

Camera and pixel convention (exact)
-----------------------------------
MuJoCo's camera frame: the camera looks along its local -z, +x is right, +y is up. ``cam_mat`` is
MuJoCo's ``cam_xmat.reshape(3, 3)`` (columns = camera x, y, z axes in world coordinates). Pixel
(i, j), row 0 at the top, looks through its centre: with f = (H/2) / tan(fovy/2),
``dir_cam = ((j + 0.5 - W/2) / f, -(i + 0.5 - H/2) / f, -1)``. Because every ray has camera-frame
z = -1, the ray parameter t of ``cam_pos + t * cam_mat @ dir_cam`` *is* planar depth (distance along
the camera's -z axis), so no per-pixel rescaling is needed. Output: (H, W) planar depth, misses =
``far``, clipped to [near, far] (``near`` clips values; it does not remove geometry, so an object
closer than ``near`` still occludes and reads ``near``, exactly like clipping ``mj_ray`` output).

Geometry semantics (those of MuJoCo's ``src/engine/engine_ray.c``)
------------------------------------------------------------------
* boxes (axis-aligned here): nearest non-negative face hit; from inside a box, its exit face.
* spheres: ``ray_quad`` - nearest non-negative root of |o + t v - c|^2 = r^2, rejected when the
  discriminant is below mjMINVAL (1e-15).
* planes: one-sided. Rejected when the ray's local z component > -mjMINVAL (looking at the back or
  parallel); hit t = -lpnt_z / lvec_z must be >= 0; accepted only inside the rendered rectangle in
  an axis whose half size is > 0 (half size <= 0 = unbounded in that axis).
* heightfield: MuJoCo's triangulation. Vertex (r, c) (row <-> y, column <-> x) sits at
  x = center.x - half_x + c * dx, y = center.y - half_y + r * dy, z = center.z + heights[r, c],
  dx = 2 half_x / (ncol - 1), dy = 2 half_y / (nrow - 1). Cell (r, c) holds the triangles
  {(c,r), (c+1,r+1), (c+1,r)} and {(c,r), (c+1,r+1), (c,r+1)} (edges inclusive). The field's base
  box and its four side walls are NOT modelled: our environments keep every border vertex at 0 (so
  the side walls have zero height) and keep the camera above the footprint (so the base box, which
  lies under the surface, is never the first hit). The field must be axis-aligned (no rotation).

Performance design (aimed at ~1M 64x64 frames/s on one H100 for ~50 boxes + ~50 spheres + planes)
--------------------------------------------------------------------------------------------------
* Structure of arrays: ray directions are kept as three (R,) arrays, objects as (K,) arrays per
  component, and every small rotation is written out as scalar multiply-adds (no dot_general /
  einsum that XLA would lower to a batched GEMM with a 3-long contraction).
* Each primitive family is one broadcast (R, K) elementwise expression followed by ``min`` over K,
  which XLA fuses into a single reduction kernel: nothing of size (R, K, 3) or (R, K) is stored.
  All rays share the camera origin, so per-object terms (box corner - cam_pos, sphere c - cam_pos)
  are computed once per object, and the per-ray inverse direction once per ray.
* Culling (``max_boxes`` / ``max_spheres`` = K): a conservative frustum test (bounding sphere
  against the four side planes spanned by the extreme rays, behind-the-camera plane and the far
  plane) followed by ``lax.top_k`` on distance keeps the K nearest surviving objects. Objects that
  fail the test, or are inactive, are never chosen; empty slots become a dummy parked behind the
  camera, which no ray (camera-frame z = -1) can hit. The near test uses the camera plane, not
  ``near``, because objects closer than ``near`` still occlude. With <= K survivors the result is
  identical to the unculled render; with more, only the K nearest are drawn (an approximation).
* Heightfield: exact first hit by a grid walk (a closed-form 2D DDA along each ray's major axis)
  from where the ray enters the height slab, see ``_cast_hfield`` and ``hfield_step_bound``: a
  static number of steps, each independent of the others, reduced by ``min`` like the primitives.
* Static shapes throughout; zero-size object arrays and ``hfield=None`` are static Python branches.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

MJ_MINVAL = 1e-15  # MuJoCo's mjMINVAL
_TINY = 1e-20  # direction components are floored to +/-_TINY before inversion (1/x stays finite)
_PARK = 1.0e3  # dummy (unused) objects are parked this far behind the camera
_CULL_PAD = 1e-4  # relative + absolute padding of bounding radii in the frustum test (float safety)
_HF_EPS = 1e-5  # tolerance, in cell units, of the heightfield triangle inside test (closes fp gaps)


class HeightField(NamedTuple):
    """An axis-aligned MuJoCo heightfield geom."""

    heights: jax.Array  # (nrow, ncol) metres; row <-> y, column <-> x (MuJoCo: data[r*ncol+c]*size[2])
    center: jax.Array  # (3,) world position of the hfield geom
    half_size: jax.Array  # (2,) MuJoCo hfield size[0], size[1] (half extents in x, y)


class DepthScene(NamedTuple):
    """World-frame geometry one camera can see (one environment)."""

    box_center: jax.Array  # (Nb, 3) axis-aligned boxes
    box_half: jax.Array  # (Nb, 3)
    box_active: jax.Array  # (Nb,) bool; inactive ones are invisible
    sphere_center: jax.Array  # (Ns, 3)
    sphere_radius: jax.Array  # (Ns,)
    sphere_active: jax.Array  # (Ns,) bool
    plane_pos: jax.Array  # (Np, 3)
    plane_mat: jax.Array  # (Np, 3, 3) MuJoCo geom_xmat reshaped (columns = local axes; local z = normal)
    plane_half: jax.Array  # (Np, 2) rendered rectangle half sizes; <= 0 means unbounded in that axis
    hfield: HeightField | None  # None when the scene has none (static structure)


# ----------------------------------------------------------------------------------------------
# camera


def camera_rays(height: int, width: int, fovy_deg: float) -> jax.Array:
    """(H, W, 3) camera-frame ray directions through the pixel centres, with z = -1.

    f = (H/2) / tan(fovy/2); pixel (i, j), row 0 at the top: ((j + 0.5 - W/2)/f, -(i + 0.5 - H/2)/f, -1).
    Since z = -1, the ray parameter is planar depth. Square pixels; fovy is the vertical field of view.
    """
    f = (height / 2.0) / math.tan(math.radians(fovy_deg) / 2.0)
    x = (np.arange(width, dtype=np.float64) + 0.5 - width / 2.0) / f
    y = -(np.arange(height, dtype=np.float64) + 0.5 - height / 2.0) / f
    rays = np.empty((height, width, 3), np.float64)
    rays[..., 0] = x[None, :]
    rays[..., 1] = y[:, None]
    rays[..., 2] = -1.0
    return jnp.asarray(rays, jnp.float32)


def _world_dirs(cam_mat, rays):
    """Camera-frame rays (H, W, 3) -> world directions as three (R,) arrays (elementwise, fusable)."""
    r = rays.reshape(-1, 3)
    rx, ry, rz = r[:, 0], r[:, 1], r[:, 2]
    m = cam_mat
    return tuple(m[i, 0] * rx + m[i, 1] * ry + m[i, 2] * rz for i in range(3))


def _safe_inv(v):
    """1 / v with |v| floored at _TINY (sign kept, +0 -> +_TINY): finite, so slabs never see inf*0."""
    return 1.0 / jnp.where(v >= 0, jnp.maximum(v, _TINY), jnp.minimum(v, -_TINY))


def _ray_bounds(rays):
    """(xmin, xmax, ymin, ymax) of the rays' slopes x/(-z), y/(-z): the frustum spanned by the rays."""
    r = rays.reshape(-1, 3)
    sx = r[:, 0] / -r[:, 2]
    sy = r[:, 1] / -r[:, 2]
    return sx.min(), sx.max(), sy.min(), sy.max()


# ----------------------------------------------------------------------------------------------
# culling


def _frustum_test(center, radius, cam_pos, cam_mat, bounds, far):
    """(N,) bool: may a sphere (center, radius) be hit by some ray at planar depth <= far?

    Conservative: rejects a sphere only if it lies entirely behind the camera plane (no ray with
    t >= 0 reaches it), entirely beyond planar depth ``far`` (its hits would be clipped to far, the
    value a miss gets too) or entirely outside one of the four side planes through the extreme rays.
    """
    d = [center[:, i] - cam_pos[i] for i in range(3)]
    # camera-frame coordinates p_j = sum_i d_i * m[i, j], written out (no small matmul)
    px, py, pz = (d[0] * cam_mat[0, j] + d[1] * cam_mat[1, j] + d[2] * cam_mat[2, j] for j in range(3))
    s = -pz  # planar depth of the centre
    r = radius * (1.0 + _CULL_PAD) + _CULL_PAD
    xmin, xmax, ymin, ymax = bounds
    ok = (s + r >= 0.0) & (s - r <= far)
    ok &= px - xmax * s <= r * jnp.sqrt(1.0 + xmax * xmax)
    ok &= xmin * s - px <= r * jnp.sqrt(1.0 + xmin * xmin)
    ok &= py - ymax * s <= r * jnp.sqrt(1.0 + ymax * ymax)
    ok &= ymin * s - py <= r * jnp.sqrt(1.0 + ymin * ymin)
    return ok


def _box_bound_radius(half):
    return jnp.sqrt(jnp.sum(half * half, axis=-1))


def frustum_masks(scene: DepthScene, cam_pos, cam_mat, rays, far):
    """(box_mask (Nb,), sphere_mask (Ns,)): active objects passing ``render_depth``'s frustum test."""
    cam_pos = jnp.asarray(cam_pos, jnp.float32)
    cam_mat = jnp.asarray(cam_mat, jnp.float32)
    bounds = _ray_bounds(jnp.asarray(rays, jnp.float32))
    far = jnp.float32(far)
    bm = scene.box_active & _frustum_test(
        scene.box_center, _box_bound_radius(scene.box_half), cam_pos, cam_mat, bounds, far
    )
    sm = scene.sphere_active & _frustum_test(
        scene.sphere_center, scene.sphere_radius, cam_pos, cam_mat, bounds, far
    )
    return bm, sm


def frustum_count(scene: DepthScene, cam_pos, cam_mat, rays, far):
    """(n_boxes, n_spheres) int32: how many active objects pass the frustum test of ``render_depth``.

    ``render_depth(..., max_boxes=K, max_spheres=K)`` equals the unculled render whenever both counts
    are <= K. The frustum is the one spanned by ``rays`` (the same test the renderer uses).
    """
    bm, sm = frustum_masks(scene, cam_pos, cam_mat, rays, far)
    return jnp.sum(bm, dtype=jnp.int32), jnp.sum(sm, dtype=jnp.int32)


def _select(center, radius, active, k, cam_pos, cam_mat, bounds, far):
    """Indices (k,) of the k nearest active objects passing the frustum test, and their validity."""
    ok = active & _frustum_test(center, radius, cam_pos, cam_mat, bounds, far)
    dist = jnp.sqrt(jnp.sum((center - cam_pos) ** 2, axis=-1)) - radius
    score = jnp.where(ok, -dist, -jnp.inf)
    _, idx = jax.lax.top_k(score, k)
    return idx, ok[idx]


def _park(valid, center, cam_pos, cam_mat):
    """Replace invalid object centres by a point _PARK metres behind the camera (never hit)."""
    behind = cam_pos + _PARK * cam_mat[:, 2]
    return jnp.where(valid[:, None], center, behind[None, :])


# ----------------------------------------------------------------------------------------------
# primitives: each returns (R,) nearest hit parameter, inf for a miss


def _cast_boxes(cam_pos, inv, center, half):
    """Slab test of all rays against K axis-aligned boxes, min over boxes (one fused reduction)."""
    tn = tf = None
    for a in range(3):
        lo = (center[:, a] - half[:, a]) - cam_pos[a]  # (K,) per-object, shared by all rays
        hi = (center[:, a] + half[:, a]) - cam_pos[a]
        t1 = inv[a][:, None] * lo[None, :]
        t2 = inv[a][:, None] * hi[None, :]
        lo_t, hi_t = jnp.minimum(t1, t2), jnp.maximum(t1, t2)
        tn = lo_t if tn is None else jnp.maximum(tn, lo_t)
        tf = hi_t if tf is None else jnp.minimum(tf, hi_t)
    hit = (tn <= tf) & (tf >= 0.0)
    t = jnp.where(tn >= 0.0, tn, tf)  # from inside a box: its exit face (as ray_box)
    return jnp.min(jnp.where(hit, t, jnp.inf), axis=1)


def _cast_spheres(cam_pos, v, center, radius):
    """MuJoCo ray_sphere / ray_quad for K spheres, min over spheres.

    Same roots and acceptance as ray_quad (discriminant b^2 - a c = a (r^2 - d^2) >= mjMINVAL, nearest
    non-negative root), but evaluated in the cancellation-free form t = t_c -/+ sqrt((r^2 - d^2) / a)
    with d the ray-centre distance computed from the closest point: b^2 - a c lost up to 6e-5 m in
    float32 near silhouettes (measured), this form keeps ~1e-6 m.
    """
    dif = [cam_pos[i] - center[:, i] for i in range(3)]  # (K,)
    a = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]  # (R,)
    inv_a = (1.0 / a)[:, None]
    b = v[0][:, None] * dif[0][None, :] + v[1][:, None] * dif[1][None, :] + v[2][:, None] * dif[2][None, :]
    tc = -b * inv_a  # parameter of the closest approach
    q = [dif[i][None, :] + tc * v[i][:, None] for i in range(3)]
    h = (radius * radius)[None, :] - (q[0] * q[0] + q[1] * q[1] + q[2] * q[2])
    s = jnp.sqrt(jnp.maximum(h, 0.0) * inv_a)
    x0, x1 = tc - s, tc + s
    t = jnp.where(x0 >= 0.0, x0, jnp.where(x1 >= 0.0, x1, jnp.inf))
    return jnp.min(jnp.where(a[:, None] * h >= MJ_MINVAL, t, jnp.inf), axis=1)


def _cast_planes(cam_pos, v, pos, mat, half):
    """MuJoCo ray_plane (one-sided, optional finite rectangle) for Np planes, min over planes."""
    d = [cam_pos[i] - pos[:, i] for i in range(3)]  # (Np,)
    lp = [d[0] * mat[:, 0, j] + d[1] * mat[:, 1, j] + d[2] * mat[:, 2, j] for j in range(3)]
    lv = [
        v[0][:, None] * mat[None, :, 0, j]
        + v[1][:, None] * mat[None, :, 1, j]
        + v[2][:, None] * mat[None, :, 2, j]
        for j in range(3)
    ]  # (R, Np)
    front = lv[2] < -MJ_MINVAL
    x = -lp[2][None, :] / jnp.where(front, lv[2], -1.0)
    p0 = lp[0][None, :] + x * lv[0]
    p1 = lp[1][None, :] + x * lv[1]
    h0, h1 = half[None, :, 0], half[None, :, 1]
    inside = ((h0 <= 0.0) | (jnp.abs(p0) <= h0)) & ((h1 <= 0.0) | (jnp.abs(p1) <= h1))
    return jnp.min(jnp.where(front & (x >= 0.0) & inside, x, jnp.inf), axis=1)


# ----------------------------------------------------------------------------------------------
# heightfield


def hfield_step_bound(rays, cam_height, height_range, far, cell_x, cell_y=None) -> int:
    """Steps (``hfield_steps``) that make the heightfield walk exact for every ray of ``rays``.

    ``cam_height``: camera height above the field's lowest point (z = center.z + min(heights));
    ``height_range``: max(heights) - min(heights); ``far``: planar-depth range; ``cell_*``: dx, dy.
    Valid for any camera attitude.

    Derivation. The walk covers the ray from where it enters the slab [hmin, hmax] (or the footprint)
    until it leaves the slab, the footprint, planar depth ``far`` or hits a nearer object. At planar
    depth t a ray has travelled t |v_xy| <= t |v| horizontally (|v| = |dir_cam|, camera z = -1). For
    a camera h > range above hmin, a descending ray with |v_z| >= h/far spends range/|v_z| <=
    far range/h of t inside the slab; one with |v_z| < h/far is cut at far after entering at
    (h - range)/|v_z| > far (h - range)/h, again < far range/h of t. So the covered horizontal length
    is L <= far |v|_max range / h (L <= far |v|_max when h <= range). The walk advances one cell per
    step along the ray's major grid axis (the one its xy direction changes fastest in cell units), so
    it needs the number of major-axis cells a segment of length L overlaps: <= ceil(L / min(dx, dy)) + 1.

    Example: 64x64, fovy 60 deg (|v|_max = 1.283), camera 0.3 m above the lowest point, 5 cm relief,
    far 10 m, 0.12 m cells: L <= 2.14 m -> 19 steps, so the default 32 is exact for cameras at least
    0.175 m above the lowest point; 10 cm relief seen from 0.3 m needs 37.
    """
    r = np.asarray(rays, np.float64).reshape(-1, 3)
    vmax = float(np.max(np.linalg.norm(r / -r[:, 2:3], axis=1)))
    cell_y = cell_x if cell_y is None else cell_y
    frac = 1.0 if cam_height <= height_range else height_range / cam_height
    length = far * vmax * frac
    return int(math.ceil(length / min(cell_x, cell_y) - 1e-9)) + 1


def _tri_hit(z00, z10, z01, z11, u0, w0, du, dw, vz, ozr):
    """Nearest hit (inf if none) of a ray with the two triangles of one cell, in cell-local units.

    Cell-local coordinates u = (x - x_c)/dx, w = (y - y_r)/dy in [0, 1]; along the ray u = u0 + t du,
    w = w0 + t dw, z = ozr + t vz (z relative to the field's centre). Triangle A = {(0,0),(1,1),(1,0)}
    (w <= u) lies on z = z00 + (z10 - z00) u + (z11 - z10) w, triangle B = {(0,0),(1,1),(0,1)}
    (u <= w) on z = z00 + (z11 - z01) u + (z01 - z00) w: MuJoCo's two triangles of cell (r, c).
    Edges are inclusive with a _HF_EPS tolerance, so the shared diagonal and cell borders leave no
    floating-point pinholes; hits must have t >= 0 (ray_triangle's sol >= 0).
    """
    lo, hi = -_HF_EPS, 1.0 + _HF_EPS
    a, b = z10 - z00, z11 - z10
    ta = (z00 + a * u0 + b * w0 - ozr) / (vz - a * du - b * dw)
    ua, wa = u0 + ta * du, w0 + ta * dw
    ok_a = (ta >= 0.0) & (wa >= lo) & (ua <= hi) & (wa <= ua + _HF_EPS)
    a, b = z11 - z01, z01 - z00
    tb = (z00 + a * u0 + b * w0 - ozr) / (vz - a * du - b * dw)
    ub, wb = u0 + tb * du, w0 + tb * dw
    ok_b = (tb >= 0.0) & (ub >= lo) & (wb <= hi) & (ub <= wb + _HF_EPS)
    return jnp.minimum(jnp.where(ok_a, ta, jnp.inf), jnp.where(ok_b, tb, jnp.inf))


def _cast_hfield(hf: HeightField, cam_pos, v, inv, t_limit, steps, bounds, unroll):
    """Exact first hit of every ray with the heightfield triangles: a grid walk along the major axis.

    Segment: t in [t0, t1], t0 = max(0, entry into the slab z in [hmin, hmax], entry into the
    footprint), t1 = min(slab exit, footprint exit, t_limit) with t_limit = min(far, nearest other
    hit): beyond it the heightfield cannot change the pixel.

    Walk (a 2D DDA in closed form). Per ray, the major axis is x if |v_x|/dx >= |v_y|/dy, else y.
    Step k visits the k-th major-axis cell column (or row) m_k = m_0 + k sign(v_major) from the one
    holding the ray at t0. Crossing one major cell moves the minor coordinate by <= 1 cell, so inside
    it (clipped to [t0, t1]) the ray's xy projection lies in at most two adjacent cells, n_lo and
    n_lo + 1, found in closed form; both cells (four triangles) are tested. Every step depends only on
    k and per-ray constants - no carried DDA state - so the steps form one broadcast (rays, steps)
    expression reduced by ``min`` (``unroll=True``; written so XLA can fuse it, gathers included,
    into one reduction kernel) or a ``lax.fori_loop`` carrying only the running minimum (``unroll`` =
    int). Every reported t is a real triangle hit and all cells up to t1 are visited, so the minimum
    is the exact first hit.

    Why not the textbook DDA (carry the cell, step to the neighbour whose boundary comes first)?
    Measured on XLA:CPU, 32 steps: unrolled, its carried cell indices get re-derived inside every
    later step's fusion (46k HLO instructions vs 1.9k rolled, 10-16 s compile, 4x slower than the
    rolled loop); rolled, every step is a while-loop iteration whose state goes through memory (on
    GPU: HBM traffic plus a host sync per step). The closed form has neither problem and needs
    fewer steps (one per major-axis cell, not per cell), at twice the triangle tests per step; on
    XLA:CPU the rolled textbook DDA was still ~2x faster (64 frames, 32 steps: 143 ms vs 331 ms for
    this walk's fori form, 414 ms for its broadcast form) - the choice here targets the GPU.

    Steps running out. If the last step's cell ends before t1 and no triangle was hit, the ray is
    *unresolved*: it gets the hit of the z = hmin plane (center.z + min(heights)) if that point lies
    inside the footprint, else a heightfield miss (the pixel shows what lies behind, or far). The
    plane fallback is never nearer than the true surface (a ray entering from above must cross the
    surface before reaching hmin inside the footprint) and at most (hmax - hmin)/|v_z| farther in
    planar depth; the miss case invents no surface (the unresolved stretch may pass above the
    terrain and leave the footprint). ``hfield_fallback_mask`` reports these pixels; with
    ``steps >= hfield_step_bound(...)`` there are none. Returns (t, unresolved mask).
    """
    heights = jnp.asarray(hf.heights, jnp.float32)
    nrow, ncol = heights.shape
    if nrow < 2 or ncol < 2:
        raise ValueError("heightfield needs at least 2 x 2 vertices")
    flat = heights.reshape(-1)
    center = jnp.asarray(hf.center, jnp.float32)
    half = jnp.asarray(hf.half_size, jnp.float32)
    if bounds is None:
        hmin, hmax = jnp.min(heights), jnp.max(heights)
    else:
        hmin, hmax = jnp.float32(bounds[0]), jnp.float32(bounds[1])
    dxc = 2.0 * half[0] / (ncol - 1)
    dyc = 2.0 * half[1] / (nrow - 1)
    ozr = cam_pos[2] - center[2]  # camera height in the field's frame

    def slab(lo, hi, o, iv):
        t1 = (lo - o) * iv
        t2 = (hi - o) * iv
        return jnp.minimum(t1, t2), jnp.maximum(t1, t2)

    ax, bx = slab(center[0] - half[0], center[0] + half[0], cam_pos[0], inv[0])
    ay, by = slab(center[1] - half[1], center[1] + half[1], cam_pos[1], inv[1])
    az, bz = slab(hmin, hmax, ozr, inv[2])
    t0 = jnp.maximum(jnp.maximum(ax, ay), jnp.maximum(az, 0.0))
    t1 = jnp.minimum(jnp.minimum(bx, by), jnp.minimum(bz, t_limit))
    seg = t0 <= t1
    t0 = jnp.where(seg, t0, 0.0)
    t1 = jnp.where(seg, t1, 0.0)

    # grid coordinates along the ray: U = (x - x0)/dx = uo + t du (columns), W = wo + t dw (rows)
    uo = (cam_pos[0] - (center[0] - half[0])) / dxc
    wo = (cam_pos[1] - (center[1] - half[1])) / dyc
    du, dw = v[0] / dxc, v[1] / dyc
    inv_du, inv_dw = inv[0] * dxc, inv[1] * dyc
    xmaj = jnp.abs(du) >= jnp.abs(dw)
    mo = jnp.where(xmaj, uo, wo)  # major axis: origin, direction, 1/direction, cell count
    dm = jnp.where(xmaj, du, dw)
    inv_dm = jnp.where(xmaj, inv_du, inv_dw)
    no, dn = jnp.where(xmaj, wo, uo), jnp.where(xmaj, dw, du)
    n_maj = jnp.where(xmaj, ncol - 1, nrow - 1)  # cells along the major / minor axis
    n_min = jnp.where(xmaj, nrow - 1, ncol - 1)
    s_maj = jnp.where(xmaj, 1, ncol)  # flat-index stride of a major / minor step
    s_min = jnp.where(xmaj, ncol, 1)
    sign = jnp.where(dm >= 0.0, 1, -1)
    m0 = jnp.floor(jnp.clip(mo + t0 * dm, 0.0, n_maj - 1.0)).astype(jnp.int32)
    vz = v[2]

    def visit(k, col):
        """Nearest hit among the <= 2 cells of major step k (k: int, or (1, S) for all steps)."""
        e = (lambda x: x[:, None]) if col else (lambda x: x)
        m = e(m0) + k * e(sign)
        live = (m >= 0) & (m <= e(n_maj) - 1)
        mf = m.astype(jnp.float32)
        ta = (mf - e(mo)) * e(inv_dm)
        tb = (mf + 1.0 - e(mo)) * e(inv_dm)
        lo_t = jnp.maximum(jnp.minimum(ta, tb), e(t0))
        hi_t = jnp.minimum(jnp.maximum(ta, tb), e(t1))
        live &= lo_t <= hi_t
        n_a = e(no) + lo_t * e(dn)
        n_b = e(no) + hi_t * e(dn)
        n = jnp.clip(jnp.floor(jnp.minimum(n_a, n_b)), 0.0, e(n_min) - 1.0).astype(jnp.int32)
        two = n + 1 <= e(n_min) - 1  # is there a second cell beyond n
        base = m.clip(0, None) * e(s_maj) + n * e(s_min)
        base = jnp.where(live, base, 0)
        n2 = jnp.where(two, 2, 1) * e(s_min)
        # the 3 x 2 vertex block (major offset a, minor offset b): z[a][b]
        z = [[flat[base + a * e(s_maj) + b] for b in (0, e(s_min), n2)] for a in (0, 1)]
        xm = e(xmaj)
        nf = n.astype(jnp.float32)
        best = jnp.inf
        for j in (0, 1):
            # cell (c, r) and its corners z00, z10 (c+1), z01 (r+1), z11
            c = jnp.where(xm, mf, nf + j)
            r = jnp.where(xm, nf + j, mf)
            z00, z11 = z[0][j], z[1][j + 1]
            z10 = jnp.where(xm, z[1][j], z[0][j + 1])
            z01 = jnp.where(xm, z[0][j + 1], z[1][j])
            t = _tri_hit(z00, z10, z01, z11, uo - c, wo - r, e(du), e(dw), e(vz), ozr)
            ok = live if j == 0 else live & two
            best = jnp.minimum(best, jnp.where(ok, t, jnp.inf))
        return best

    if unroll is True:
        best = jnp.min(visit(jnp.arange(steps, dtype=jnp.int32)[None, :], True), axis=1)
    else:
        best = jax.lax.fori_loop(
            0, steps, lambda k, b: jnp.minimum(b, visit(k, False)), jnp.full_like(t0, jnp.inf), unroll=unroll
        )

    # covered: the last step's major cell ends at or beyond t1 (or the walk left the grid)
    m_last = (m0 + (steps - 1) * sign).astype(jnp.float32)
    t_cov = (m_last + jnp.where(sign > 0, 1.0, 0.0) - mo) * inv_dm
    unresolved = seg & (best == jnp.inf) & (t_cov < t1)
    t_fb = (hmin - ozr) * inv[2]  # hit of the z = hmin plane
    fb_ok = (vz < 0.0) & (t_fb >= 0.0) & (t_fb >= jnp.maximum(ax, ay)) & (t_fb <= jnp.minimum(bx, by))
    t = jnp.where(best < jnp.inf, best, jnp.where(unresolved & fb_ok, t_fb, jnp.inf))
    return jnp.where(seg, t, jnp.inf), unresolved


# ----------------------------------------------------------------------------------------------
# renderer


def _render(
    scene,
    cam_pos,
    cam_mat,
    rays,
    near,
    far,
    max_boxes,
    max_spheres,
    hfield_steps,
    hfield_bounds,
    hfield_unroll,
):
    height, width = rays.shape[0], rays.shape[1]
    rays = jnp.asarray(rays, jnp.float32)
    cam_pos = jnp.asarray(cam_pos, jnp.float32)
    cam_mat = jnp.asarray(cam_mat, jnp.float32).reshape(3, 3)
    near = jnp.float32(near)
    far = jnp.float32(far)
    v = _world_dirs(cam_mat, rays)
    inv = tuple(_safe_inv(vi) for vi in v)
    n_rays = v[0].shape[0]
    t = jnp.full((n_rays,), jnp.inf, jnp.float32)
    bounds = None

    nb = scene.box_center.shape[0]
    if nb > 0 and (max_boxes is None or max_boxes > 0):
        center = jnp.asarray(scene.box_center, jnp.float32)
        half = jnp.asarray(scene.box_half, jnp.float32)
        active = jnp.asarray(scene.box_active, bool)
        if max_boxes is not None and max_boxes < nb:
            bounds = _ray_bounds(rays)
            idx, active = _select(
                center, _box_bound_radius(half), active, max_boxes, cam_pos, cam_mat, bounds, far
            )
            center, half = center[idx], half[idx]
        center = _park(active, center, cam_pos, cam_mat)
        half = jnp.where(active[:, None], half, 1.0)
        t = jnp.minimum(t, _cast_boxes(cam_pos, inv, center, half))

    ns = scene.sphere_center.shape[0]
    if ns > 0 and (max_spheres is None or max_spheres > 0):
        center = jnp.asarray(scene.sphere_center, jnp.float32)
        radius = jnp.asarray(scene.sphere_radius, jnp.float32)
        active = jnp.asarray(scene.sphere_active, bool)
        if max_spheres is not None and max_spheres < ns:
            bounds = _ray_bounds(rays) if bounds is None else bounds
            idx, active = _select(center, radius, active, max_spheres, cam_pos, cam_mat, bounds, far)
            center, radius = center[idx], radius[idx]
        center = _park(active, center, cam_pos, cam_mat)
        radius = jnp.where(active, radius, 1.0)
        t = jnp.minimum(t, _cast_spheres(cam_pos, v, center, radius))

    if scene.plane_pos.shape[0] > 0:
        t = jnp.minimum(
            t,
            _cast_planes(
                cam_pos,
                v,
                jnp.asarray(scene.plane_pos, jnp.float32),
                jnp.asarray(scene.plane_mat, jnp.float32).reshape(-1, 3, 3),
                jnp.asarray(scene.plane_half, jnp.float32),
            ),
        )

    unresolved = jnp.zeros((n_rays,), bool)
    if scene.hfield is not None:
        t_hf, unresolved = _cast_hfield(
            scene.hfield, cam_pos, v, inv, jnp.minimum(t, far), hfield_steps, hfield_bounds, hfield_unroll
        )
        t = jnp.minimum(t, t_hf)

    depth = jnp.clip(jnp.where(t < jnp.inf, t, far), near, far)
    return depth.reshape(height, width), unresolved.reshape(height, width)


def render_depth(
    scene: DepthScene,
    cam_pos,
    cam_mat,
    rays,
    near,
    far,
    *,
    max_boxes: int | None = None,
    max_spheres: int | None = None,
    hfield_steps: int = 32,
    hfield_bounds: tuple[float, float] | None = None,
    hfield_unroll: bool | int = True,
) -> jax.Array:
    """(H, W) planar depth in metres along the camera's -z axis; misses = far; clipped to [near, far].

    scene: one environment's ``DepthScene``; cam_pos (3,); cam_mat (3, 3) = MuJoCo cam_xmat reshaped;
    rays: (H, W, 3) from ``camera_rays`` (camera-frame z must be -1). Pure, jit/vmap-able, float32.

    max_boxes / max_spheres: None tests every object (exact); an int K keeps the K nearest objects that
    pass the conservative frustum test (identical to the exact render whenever <= K pass, see
    ``frustum_count``). hfield_steps: static number of heightfield walk steps (exact when
    >= ``hfield_step_bound``; see ``_cast_hfield`` for what happens when they run out). hfield_bounds:
    optional static (min(heights), max(heights)) or looser; None reduces the heights array every
    call. hfield_unroll: True (default) evaluates all walk steps as one broadcast (rays, steps)
    expression reduced by ``min`` - one fused kernel on GPU; an int runs ``lax.fori_loop`` with that
    ``unroll`` (about 1.25x faster on XLA:CPU, measured; the default targets the GPU).
    """
    depth, _ = _render(
        scene,
        cam_pos,
        cam_mat,
        rays,
        near,
        far,
        max_boxes,
        max_spheres,
        hfield_steps,
        hfield_bounds,
        hfield_unroll,
    )
    return depth


def hfield_fallback_mask(
    scene: DepthScene,
    cam_pos,
    cam_mat,
    rays,
    near,
    far,
    *,
    max_boxes: int | None = None,
    max_spheres: int | None = None,
    hfield_steps: int = 32,
    hfield_bounds: tuple[float, float] | None = None,
    hfield_unroll: bool | int = True,
) -> jax.Array:
    """(H, W) bool: pixels whose heightfield walk ran out of steps (same arguments as ``render_depth``).

    Those pixels got the z = min-height plane fallback (or a miss), not the exact surface; all False
    when ``hfield_steps >= hfield_step_bound(...)`` or the scene has no heightfield.
    """
    _, unresolved = _render(
        scene,
        cam_pos,
        cam_mat,
        rays,
        near,
        far,
        max_boxes,
        max_spheres,
        hfield_steps,
        hfield_bounds,
        hfield_unroll,
    )
    return unresolved


# ----------------------------------------------------------------------------------------------
# observation pipeline


def salt_noise(rng, depth, far, min_pixels: int = 3, max_pixels: int = 30) -> jax.Array:
    """Set K ~ U{min_pixels, ..., max_pixels} (both inclusive) distinct random pixels of every frame to far.

    depth: (..., H, W); every (H, W) frame draws its own K and pixels. The pixels are the first K of a
    random ordering (top_k of uniform scores), so they are distinct and the count is exact. (The
    reference code draws 3..29, i.e. randint(3, 30): pass max_pixels=29 to reproduce it.)
    """
    depth = jnp.asarray(depth)
    shape = depth.shape
    n_pix = shape[-2] * shape[-1]
    max_pixels = min(int(max_pixels), n_pix)
    min_pixels = min(int(min_pixels), max_pixels)
    if max_pixels <= 0:
        return depth
    frames = depth.reshape(-1, n_pix)
    keys = jax.random.split(rng, frames.shape[0])
    slots = jnp.arange(max_pixels)

    def one(key, frame):
        k_count, k_pix = jax.random.split(key)
        count = jax.random.randint(k_count, (), min_pixels, max_pixels + 1)
        _, idx = jax.lax.top_k(jax.random.uniform(k_pix, (n_pix,)), max_pixels)
        vals = jnp.where(slots < count, jnp.asarray(far, frame.dtype), frame[idx])
        return frame.at[idx].set(vals, unique_indices=True)

    return jax.vmap(one)(keys, frames).reshape(shape)


def normalize_depth(depth) -> jax.Array:
    """The reference pipeline's depth normalisation: x = sqrt(log(d + 1)), then (x - 1.25) / 0.425.

    log then sqrt compress the range so that near obstacles keep resolution; the affine map centres
    and scales it: x = 1.25 is d = exp(1.5625) - 1 = 3.77 m, and over the clipped range [0.3, 10] m
    x spans [0.512, 1.549], i.e. the output spans [-1.74, 0.70] - roughly zero mean and unit scale
    for typical scenes (the mid range dominates), as a network input wants.
    """
    x = jnp.sqrt(jnp.log(depth + 1.0))
    return (x - 1.25) / 0.425


def push_frame(stack, frame) -> jax.Array:
    """Push ``frame`` (..., H, W) onto ``stack`` (..., F, H, W), newest first; the oldest frame drops out."""
    return jnp.concatenate([frame[..., None, :, :], stack[..., :-1, :, :]], axis=-3)
