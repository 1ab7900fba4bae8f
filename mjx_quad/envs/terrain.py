"""Rugged ground: a MuJoCo heightfield re-sampled per episode.

MuJoCo stores a heightfield as `nrow x ncol` vertices (rows along y, columns along x) scaled by
`size[2]`; the surface between vertices is two triangles per cell, so a step between two blocks of
constant height becomes a one-cell ramp (0.05 m over 0.12 m, ~23 deg). The reference code's
terrain is U(0, h) per 2x2 block at 0.12 m spacing; the paper caps h at 5 cm.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from mjx_quad.config import SceneConfig


@dataclasses.dataclass(frozen=True)
class TerrainGrid:
    """Static geometry of the heightfield (its heights are per episode)."""

    nrow: int
    ncol: int
    center: tuple[float, float, float]  # hfield geom position
    half_size: tuple[float, float]  # MuJoCo hfield size[0], size[1]
    max_height: float  # MuJoCo hfield size[2]: heights = data * max_height
    base: float = 0.02  # MuJoCo hfield size[3], the slab below z = 0

    @property
    def spacing(self) -> tuple[float, float]:
        return (2 * self.half_size[0] / (self.ncol - 1), 2 * self.half_size[1] / (self.nrow - 1))

    def vertex_xy(self) -> tuple[np.ndarray, np.ndarray]:
        """(ncol,), (nrow,) world x of each column and y of each row."""
        xs = self.center[0] - self.half_size[0] + self.spacing[0] * np.arange(self.ncol)
        ys = self.center[1] - self.half_size[1] + self.spacing[1] * np.arange(self.nrow)
        return xs, ys


def terrain_grid(scene: SceneConfig) -> TerrainGrid:
    (x0, x1), (y0, y1) = scene.terrain_x, scene.terrain_y
    ncol = int(round((x1 - x0) / scene.terrain_spacing)) + 1
    nrow = int(round((y1 - y0) / scene.terrain_spacing)) + 1
    return TerrainGrid(
        nrow=nrow,
        ncol=ncol,
        center=((x0 + x1) / 2, (y0 + y1) / 2, 0.0),
        half_size=((x1 - x0) / 2, (y1 - y0) / 2),
        max_height=scene.terrain_max_height,
    )


def sample_heights(rng: jax.Array, grid: TerrainGrid, scene: SceneConfig) -> jax.Array:
    """(nrow, ncol) heights in metres: U(0, max) per block, 0 on the border and around the spawn."""
    b = scene.terrain_block
    blocks = jax.random.uniform(rng, (-(-grid.nrow // b), -(-grid.ncol // b)), maxval=grid.max_height)
    heights = jnp.repeat(jnp.repeat(blocks, b, axis=0), b, axis=1)[: grid.nrow, : grid.ncol]
    xs, ys = grid.vertex_xy()
    spawn = (np.abs(xs)[None, :] <= scene.spawn_flat_half) & (np.abs(ys)[:, None] <= scene.spawn_flat_half)
    border = np.zeros((grid.nrow, grid.ncol), bool)
    border[[0, -1], :] = True
    border[:, [0, -1]] = True
    return jnp.where(jnp.asarray(spawn | border), 0.0, heights)


def height_at(heights: jax.Array, grid: TerrainGrid, xy: jax.Array) -> jax.Array:
    """Ground height (m) under world point xy (2,), interpolated on MuJoCo's triangles."""
    dx, dy = grid.spacing
    u = (xy[0] - grid.center[0] + grid.half_size[0]) / dx
    v = (xy[1] - grid.center[1] + grid.half_size[1]) / dy
    c = jnp.clip(jnp.floor(u), 0, grid.ncol - 2).astype(jnp.int32)
    r = jnp.clip(jnp.floor(v), 0, grid.nrow - 2).astype(jnp.int32)
    fu, fv = jnp.clip(u - c, 0.0, 1.0), jnp.clip(v - r, 0.0, 1.0)
    h00, h11 = heights[r, c], heights[r + 1, c + 1]
    h01, h10 = heights[r, c + 1], heights[r + 1, c]  # (row, col): h01 is +x, h10 is +y
    # The cell's diagonal runs (c, r) -> (c+1, r+1): below it (fu >= fv) the triangle has the +x corner.
    lower = h00 + fu * (h01 - h00) + fv * (h11 - h01)
    upper = h00 + fv * (h10 - h00) + fu * (h11 - h10)
    return jnp.where(fu >= fv, lower, upper)
