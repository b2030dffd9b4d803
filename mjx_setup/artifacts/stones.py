"""Stepping stones: a 2.4 m field of square stones on a grid across the width, side 0.5 - 0.2 d m,
gaps 0.05 + 0.15 d m between them, tops at 0 +- 0.03 d m, the grid's y offset random (ours)."""
import jax
import jax.numpy as jnp
import numpy as np

from mjx_setup.artifacts.base import Artifact, box

FIELD_LENGTH = 2.4
SIDE = (0.5, -0.2)
GAP = (0.05, 0.15)
JITTER = 0.03


def dimensions(d):
  return dict(side=SIDE[0] + SIDE[1] * d, gap=GAP[0] + GAP[1] * d)


def profile(key, d, x, y, grid):
  k_y, k_height = jax.random.split(key)
  side = SIDE[0] + SIDE[1] * d
  pitch = side + GAP[0] + GAP[1] * d
  y0 = jax.random.uniform(k_y, (), maxval=pitch)
  # The smallest pitch is 0.3 m: enough stones for the field and the grid's width.
  n_along = int(np.ceil(FIELD_LENGTH / 0.3)) + 1
  n_across = int(np.ceil(grid.width / 0.3)) + 3
  y_rel = y + grid.width / 2 - y0
  jitter = JITTER * d * jax.random.uniform(k_height, (n_across, n_along), minval=-1, maxval=1)
  ix = jnp.floor(x / pitch).astype(jnp.int32)
  iy = jnp.floor(y_rel / pitch).astype(jnp.int32) + 1
  on_x = (x - ix * pitch) < side
  on_y = (y_rel - (iy - 1) * pitch) < side
  top = jitter[jnp.clip(iy, 0, n_across - 1)[:, None], jnp.clip(ix, 0, n_along - 1)[None, :]]
  stones = jnp.where(on_y[:, None] & on_x[None, :], top, grid.z_low)
  return box(x, 0.0, FIELD_LENGTH)[None, :] * stones, jnp.asarray(FIELD_LENGTH)


ARTIFACT = Artifact(
    name="stones", code=5, profile=profile, dimensions=dimensions, max_length=FIELD_LENGTH,
    description="a 2.4 m field of stepping stones",
    paper={"sequence_failures": {"all": (86, 96), "without_jump": (142, 90)}})
