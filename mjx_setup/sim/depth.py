"""Depth camera: a ray-cast over the heightfield surface (`mjx.ray` has no heightfield case).

The camera follows the paper: 48x48x1 pixels, 60 degree field of view, mounted on the base, moving
with it in translation and yaw and gimballed in roll and pitch, pitched 60 degrees down so the rays
span 30 to 90 degrees below the horizon. A pixel is the distance along its ray from the camera,
mapped from [0.25, 2] m to [0, 1]; no hit within 2 m reads 1. Only the terrain is seen, not the
robot's own legs.

Why it is fast on a CPU. A frame for 256 envs is 590k rays, and the budget is the cost of the six
physics steps it covers (~0.15 s here). So each ray may afford only ~20 surface lookups, and they
must hit cache:
  * every env first cuts out the patch of the heightfield within `far` of the camera (a contiguous
    slice, ~80x80 cells), so every lookup is a scalar gather from a small, cache-resident array;
  * the patch's min/max heights bound where a downward ray can meet the surface: t is searched
    only in [t(z = max), t(z = min)] intersected with [near, far] (on flat ground that interval is
    a point);
  * in it, evenly spaced points find the first point below the surface, `bisections` halve that
    bracket, and a final linear solve on the last bracket is exact wherever the surface is one
    plane there (MuJoCo's two triangles per cell, see terrain.height_at);
  * steep rays cover less ground per metre of height, so image rows are searched in bands with
    fewer samples the steeper they look (`row_bands`): 16 for the top rows, 4 for the bottom.
Features thinner than the sample spacing (the ridge of a hurdle seen at a grazing angle) can be
missed; tests/test_depth.py measures the agreement with `mujoco.mj_ray` on random terrains and
poses, and bench/throughput.py the cost.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from mjx_setup.sim import terrain as terrain_lib


@dataclasses.dataclass(frozen=True)
class CameraSpec:
  resolution: int = 48
  fov_deg: float = 60.0            # vertical and horizontal
  pitch_deg: float = 60.0          # downward tilt of the optical axis
  near: float = 0.25
  far: float = 2.0
  offset: tuple = (0.1, 0.0, 0.1)  # camera position in the base's yaw frame (m)
  samples: int = 24                # coarse samples per ray (chosen by measurement: docs/simulation.md)
  bisections: int = 2              # halvings of the first bracket before the linear solve


DEFAULT_CAMERA = CameraSpec()


def ray_directions(camera: CameraSpec = DEFAULT_CAMERA) -> np.ndarray:
  """Unit ray directions (H, W, 3) in the yaw frame (x forward, y left, z up); row 0 is the top."""
  n = camera.resolution
  tan_half = np.tan(np.deg2rad(camera.fov_deg) / 2)
  px = (2 * (np.arange(n) + 0.5) / n - 1) * tan_half          # right, per column
  py = (1 - 2 * (np.arange(n) + 0.5) / n) * tan_half          # up, per row
  px, py = np.meshgrid(px, py)                                # (row, col)
  p = np.deg2rad(camera.pitch_deg)
  forward = np.array([np.cos(p), 0.0, -np.sin(p)])
  up = np.array([np.sin(p), 0.0, np.cos(p)])
  left = np.array([0.0, 1.0, 0.0])
  dirs = forward + py[..., None] * up - px[..., None] * left
  return dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)


def camera_pose(base_pos: jax.Array, yaw: jax.Array, camera: CameraSpec = DEFAULT_CAMERA):
  """Camera origin (3,) and yaw rotation (3, 3): translation and yaw of the base only."""
  c, s = jnp.cos(yaw), jnp.sin(yaw)
  rot = jnp.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
  return base_pos + rot @ jnp.asarray(camera.offset), rot


def _patch(heights, grid: terrain_lib.GridSpec, origin, reach: float):
  """The cells within `reach` of `origin` (xy): a flat patch, its shape and its corner (x, y)."""
  half = int(np.ceil(reach / grid.cell)) + 1
  rows, cols = min(2 * half + 1, grid.nrow), min(2 * half + 1, grid.ncol)
  c0 = jnp.floor((origin[0] - grid.x_min) / grid.cell).astype(jnp.int32) - half
  r0 = jnp.floor((origin[1] + grid.width / 2) / grid.cell).astype(jnp.int32) - half
  c0 = jnp.clip(c0, 0, grid.ncol - cols)
  r0 = jnp.clip(r0, 0, grid.nrow - rows)
  patch = jax.lax.dynamic_slice(heights, (r0, c0), (rows, cols))
  x0 = grid.x_min + c0 * grid.cell
  y0 = -grid.width / 2 + r0 * grid.cell
  return patch, x0, y0


def _surface(flat, rows: int, cols: int, u, v):
  """Surface height at patch cell coordinates (u, v); same triangles as terrain.height_at.

  Four scalar gathers from the flattened patch: on XLA:CPU this is ~3x faster than one gather of
  a stacked 4-corner slice.
  """
  u = jnp.clip(u, 0.0, cols - 1 - 1e-4)
  v = jnp.clip(v, 0.0, rows - 1 - 1e-4)
  c, r = jnp.floor(u), jnp.floor(v)
  fu, fv = u - c, v - r
  i00 = r.astype(jnp.int32) * cols + c.astype(jnp.int32)

  def at(i):
    return flat.at[i].get(mode="promise_in_bounds")

  h00, h01, h10, h11 = at(i00), at(i00 + 1), at(i00 + cols), at(i00 + cols + 1)
  # Both triangles in one expression: the twist term applies along min(fu, fv).
  return (h00 + fu * (h01 - h00) + fv * (h10 - h00)
          + jnp.minimum(fu, fv) * (h11 - h01 - h10 + h00))


def ray_distances(heights, grid: terrain_lib.GridSpec, origin, dirs, camera: CameraSpec,
                  samples: int | None = None):
  """Distance along each ray (..., 3) from `origin` to the heightfield; `far` where none.

  `samples` (default camera.samples) coarse points per ray.
  """
  samples = camera.samples if samples is None else samples
  patch, x0, y0 = _patch(heights, grid, origin, camera.far)
  rows, cols = patch.shape
  flat = patch.reshape(-1)
  hmin, hmax = patch.min(), patch.max()
  shape = dirs.shape[:-1]
  dirs = dirs.reshape(-1, 3)
  # Ray in patch cell units: u = ou + t du, v = ov + t dv; height z = oz + t dz.
  ou, ov, oz = (origin[0] - x0) / grid.cell, (origin[1] - y0) / grid.cell, origin[2]
  du, dv = dirs[:, 0] / grid.cell, dirs[:, 1] / grid.cell
  dz = jnp.minimum(dirs[:, 2], -1e-6)   # every ray of this camera points downwards

  def above(t, du, dv, dz):  # ray height minus surface height (<= 0: at or under the surface)
    return oz + t * dz - _surface(flat, rows, cols, ou + t * du, ov + t * dv)

  # 1 mm of slack so rounding cannot put the flat-ground hit just outside the interval.
  lo = jnp.clip((oz - hmax - 1e-3) / -dz, camera.near, camera.far)
  hi = jnp.clip((oz - hmin + 1e-3) / -dz, camera.near, camera.far)
  frac = jnp.linspace(0.0, 1.0, samples + 1)
  ts = lo[:, None] + (hi - lo)[:, None] * frac[None, :]
  fs = above(ts, du[:, None], dv[:, None], dz[:, None])
  hit = fs <= 0.0
  first = jnp.argmax(hit, axis=1)
  any_hit = hit.any(axis=1)
  step = (hi - lo) / samples
  t_b = lo + first * step
  t_a = t_b - step
  f_b = jnp.take_along_axis(fs, first[:, None], axis=1)[:, 0]
  f_a = jnp.take_along_axis(fs, jnp.maximum(first - 1, 0)[:, None], axis=1)[:, 0]

  def bisect(_, bracket):
    t_a, f_a, t_b, f_b = bracket
    t_m = 0.5 * (t_a + t_b)
    f_m = above(t_m, du, dv, dz)
    under = f_m <= 0.0
    return (jnp.where(under, t_a, t_m), jnp.where(under, f_a, f_m),
            jnp.where(under, t_m, t_b), jnp.where(under, f_m, f_b))

  # A loop, not unrolled: unrolled (or as extra even-step levels), XLA:CPU fuses the chain and
  # recomputes the gathers per use, 5x slower.
  t_a, f_a, t_b, f_b = jax.lax.fori_loop(0, camera.bisections, bisect, (t_a, f_a, t_b, f_b))
  # Linear solve on the last bracket (f_a > 0 >= f_b): exact where the surface is one plane there.
  t_hit = t_a + (t_b - t_a) * f_a / jnp.maximum(f_a - f_b, 1e-12)
  t_hit = jnp.where(first == 0, lo, t_hit)
  return jnp.where(any_hit, t_hit, camera.far).reshape(shape)


def block_means(image, p: int):
  """(..., H, W, C) -> (..., H/p, W/p, C): the mean of each p x p pixel block.

  A reshape and a mean, not `linen.avg_pool`: XLA:CPU's reduce_window took 2.7x as long for the
  same numbers (5120 images, forward 11.1 vs 4.1 ms)."""
  *batch, h, w, c = image.shape
  if h % p or w % p:
    raise ValueError(f"depth_pool={p} must divide the depth image's {h}x{w} pixels")
  blocks = image.reshape(tuple(batch) + (h // p, p, w // p, p, c))
  return blocks.mean(axis=(-4, -2))


def to_pixels(distance, camera: CameraSpec = DEFAULT_CAMERA):
  return jnp.clip((distance - camera.near) / (camera.far - camera.near), 0.0, 1.0)


def row_bands(camera: CameraSpec = DEFAULT_CAMERA, band_rows: int = 8):
  """Static (first_row, last_row, samples) bands: steeper rows need fewer coarse samples.

  For a given height range the search interval's horizontal length scales with 1 / tan(elevation),
  so a band gets camera.samples * tan(shallowest elevation) / tan(its shallowest elevation)
  samples (at least 4): the same horizontal spacing as the top rows at a fraction of the cost.
  """
  dirs = ray_directions(camera)
  slope = -dirs[..., 2] / np.hypot(dirs[..., 0], dirs[..., 1])   # tan(elevation below horizon)
  top = slope.min()
  bands = []
  for r0 in range(0, camera.resolution, band_rows):
    r1 = min(r0 + band_rows, camera.resolution)
    bands.append((r0, r1, max(4, int(np.ceil(camera.samples * top / slope[r0:r1].min())))))
  return tuple(bands)


def image_distances(heights, grid: terrain_lib.GridSpec, base_pos, yaw,
                    camera: CameraSpec = DEFAULT_CAMERA):
  """Ray distances (H, W) of one env's camera, searched in `row_bands`."""
  origin, rot = camera_pose(base_pos, yaw, camera)
  dirs = jnp.asarray(ray_directions(camera), jnp.float32) @ rot.T
  return jnp.concatenate([ray_distances(heights, grid, origin, dirs[r0:r1], camera, samples)
                          for r0, r1, samples in row_bands(camera)])


def depth_image(heights, grid: terrain_lib.GridSpec, base_pos, yaw,
                camera: CameraSpec = DEFAULT_CAMERA):
  """The (H, W, 1) depth image of one env, pixels in [0, 1]; vmap it for a batch."""
  return to_pixels(image_distances(heights, grid, base_pos, yaw, camera), camera)[..., None]


def reference_distances(model, data, base_pos, yaw, camera: CameraSpec = DEFAULT_CAMERA,
                        terrain_group: int = 2) -> np.ndarray:
  """The same camera in native MuJoCo C (`mujoco.mj_multiRay`): ray distances (H, W), terrain only.

  The ground truth for tests, and the depth source when an exported policy is replayed without MJX.
  """
  import mujoco  # local: the jitted path above needs no MuJoCo C

  origin, rot = camera_pose(jnp.asarray(base_pos, jnp.float32), jnp.float32(yaw), camera)
  origin = np.asarray(origin, np.float64)
  dirs = ray_directions(camera) @ np.asarray(rot, np.float64).T
  n = dirs.shape[0] * dirs.shape[1]
  groups = np.zeros(6, np.uint8)
  groups[terrain_group] = 1
  geomid = np.zeros(n, np.int32)
  dist = np.zeros(n, np.float64)
  mujoco.mj_multiRay(model, data, origin, dirs.reshape(-1).copy(), groups, 1, -1, geomid, dist,
                     None, n, camera.far)
  dist = np.where((geomid < 0) | (dist < 0) | (dist > camera.far), camera.far, dist)
  return dist.reshape(dirs.shape[:2])
