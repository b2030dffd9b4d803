"""Stairs: 4 steps up, a 0.9 m landing, 4 steps down; rise 0.05 + 0.12 d m (0.17 m, a building
stair, at d = 1), tread 0.35 m (ours)."""
import jax.numpy as jnp

from mjx_setup.artifacts.base import Artifact, WALKING_SETUP, box, walking_target

RISE = (0.05, 0.12)
TREAD, LANDING, STEPS = 0.35, 0.9, 4
LENGTH = 2 * STEPS * TREAD + LANDING


def dimensions(d):
  return dict(rise=RISE[0] + RISE[1] * d, tread=TREAD, steps=STEPS)


def profile(key, d, x, y, grid):
  del key, grid
  rise = RISE[0] + RISE[1] * d
  top = STEPS * TREAD + LANDING
  step_up = jnp.clip(jnp.floor(x / TREAD) + 1, 0, STEPS)
  step_down = jnp.clip(STEPS - jnp.floor((x - top) / TREAD), 0, STEPS)
  heights = rise * jnp.where(x < top, step_up, step_down) * box(x, 0.0, LENGTH)
  return heights[None, :] * jnp.ones((y.shape[0], 1)), jnp.asarray(LENGTH)


# The target walks on the walk's gait with a higher swing (thigh and knee flexed further mid-swing)
# to lift its feet over each 0.17 m rise. The shipped walk, unchanged, covers 20% of the way over
# full stairs on this gait, 17.5% on its own and 15.5% on the hurdles' (0.7, 1.2), where 70% of its
# runs fell before the first step (64 starts each, seed 7).
GAIT = dict(hip_lift=0.5, swing_knee=0.95)   # rad; the walk's 0.35, 0.7

# The walk's reward at the walk's weights, as for the hurdles; success is the goal past the stairs.
REWARD = ("walk", {})

# The target's run config: the walking targets' recipe (base.walking_target), episodes of 12 s: the
# 7.2-8.2 m from the starts to the goal take 8.7-9.9 s at the gait's 0.83 m/s.
TARGET = walking_target(GAIT, episode_length=720)

ARTIFACT = Artifact(
    name="stairs", code=4, profile=profile, dimensions=dimensions, max_length=LENGTH,
    description="4 steps up and down, 0.17 m rise",
    paper={"sequence_failures": {"all": (31, 65), "without_jump": (64, 49)}},
    reward=REWARD, target=TARGET, setup=WALKING_SETUP)
