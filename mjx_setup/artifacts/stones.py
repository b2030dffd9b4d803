"""Stepping stones: a 2.4 m field of square stones on a grid across the width, side 0.5 - 0.2 d m,
gaps 0.05 + 0.15 d m between them, tops at 0 +- 0.03 d m, the grid's y offset random (ours)."""
import jax
import jax.numpy as jnp
import numpy as np

from mjx_setup.artifacts.base import Artifact, NO_ASSISTANCE, WALKING_SETUP, box, walking_target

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


# The target walks on the walk's own gait. The shipped walk, unchanged, reaches the goal past the
# widest stones (d = 0) in 15.6% of its runs and covers 57.9% of the way; at d = 0.5 and 1 every
# run falls on the field (35.1% and 30.3% covered; 64 starts each, seed 7). Steps of 0.49 m, near
# the full field's 0.5 m pitch (hip amplitude 0.3 rad, period 1 s), covered less at d = 1 (28.7%).
# At d = 1, walking straight, some contact line of each sole lies over a stone for only 56% of the
# field's lateral offsets: the target must step sideways too (docs/training.md, "Walking targets").
GAIT = {}

# The walk's reward at the walk's weights, as for the hurdles; success is the goal past the field.
REWARD = ("walk", {})

# The target's run config: the walking targets' recipe (base.walking_target), episodes of 12 s: the
# 5.9-6.9 m from the starts to the goal take 7.2-8.4 s at the gait's 0.82 m/s, and the field slows it.
# No assistance, as for the gaps (base.NO_ASSISTANCE): it would carry the robot over the holes
# between the stones.
TARGET = walking_target(GAIT, episode_length=720, assist=NO_ASSISTANCE)

ARTIFACT = Artifact(
    name="stones", code=5, profile=profile, dimensions=dimensions, max_length=FIELD_LENGTH,
    description="a 2.4 m field of stepping stones",
    paper={"sequence_failures": {"all": (86, 96), "without_jump": (142, 90)}},
    reward=REWARD, target=TARGET, setup=WALKING_SETUP)
