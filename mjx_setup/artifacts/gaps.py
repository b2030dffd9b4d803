"""Gaps: two holes 0.1 + 0.3 d m wide (0.4 m at d = 1) with 0.8-1.2 m of floor between them.

The paper does not give its dimensions; ours are within one stride of a 1.2 m biped at d = 1.
"""
import jax
import jax.numpy as jnp

from mjx_setup.artifacts.base import Artifact, NO_ASSISTANCE, WALKING_SETUP, box, walking_target

WIDTH = (0.1, 0.3)    # width = a + b d
FLOOR = (0.8, 1.2)    # floor between the two gaps, uniform


def dimensions(d):
  return dict(width=WIDTH[0] + WIDTH[1] * d)


def profile(key, d, x, y, grid):
  width = WIDTH[0] + WIDTH[1] * d
  floor = jax.random.uniform(key, (), minval=FLOOR[0], maxval=FLOOR[1])
  holes = box(x, 0.0, width) + box(x, width + floor, 2 * width + floor)
  return grid.z_low * holes[None, :] * jnp.ones((y.shape[0], 1)), 2 * width + floor


# The target walks on the walk's own gait (0.33 m steps): a longer stride did not help the warm
# start. The shipped walk, unchanged, covers 28.9% of the way over full gaps on it and 33.3% at
# d = 0.5 (0.25 m gaps), against 27.5% / 32.6% with 0.49 m steps (hip amplitude 0.3 rad, period
# 1 s) and 27.5% / 31.7% with 0.41 m steps (0.25 rad, 0.9 s); every run fell into a gap (64 starts
# each, seed 7). A 0.4 m gap needs 0.6 m between footfalls (the sole is 0.2 m long): PPO's hip
# residuals (+-0.3 rad) must lengthen the step over it, as the curriculum widens the gaps.
GAIT = {}

# The walk's reward at the walk's weights, as for the hurdles; success is the goal past the gaps.
REWARD = ("walk", {})

# The target's run config: the walking targets' recipe (base.walking_target), episodes of 10 s: the
# 5.1-6.5 m from the starts to the goal (full gaps) take 6.2-7.9 s at the gait's 0.82 m/s.
# No assistance at all (base.NO_ASSISTANCE): it would carry the robot over the gaps.
TARGET = walking_target(GAIT, episode_length=600, assist=NO_ASSISTANCE)

ARTIFACT = Artifact(
    name="gaps", code=2, profile=profile, dimensions=dimensions,
    max_length=2 * (WIDTH[0] + WIDTH[1]) + FLOOR[1], description="two gaps up to 0.4 m wide",
    paper={"sequence_failures": {"all": (52, 48), "without_jump": (74, 44)}},
    reward=REWARD, target=TARGET, setup=WALKING_SETUP)
