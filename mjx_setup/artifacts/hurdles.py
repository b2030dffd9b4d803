"""Hurdles: two walls 0.1 m thick, 0.05 + 0.15 d m high (0.2 m at d = 1), 1.5 m apart (ours)."""
import jax.numpy as jnp

from mjx_setup.artifacts.base import Artifact, WALKING_SETUP, box, walking_target

HEIGHT = (0.05, 0.15)
THICKNESS, SPACING = 0.1, 1.5


def dimensions(d):
  return dict(height=HEIGHT[0] + HEIGHT[1] * d, thickness=THICKNESS)


def profile(key, d, x, y, grid):
  del key, grid
  walls = box(x, 0.0, THICKNESS) + box(x, SPACING, SPACING + THICKNESS)
  height = HEIGHT[0] + HEIGHT[1] * d
  return height * walls[None, :] * jnp.ones((y.shape[0], 1)), jnp.asarray(SPACING + THICKNESS)


# The target walks on the walk's gait with a higher swing (thigh and knee flexed further mid-swing)
# to clear the walls. The shipped walk on that gait, unchanged, covers 63% of the way over full
# hurdles against 57% on its own gait (64 starts each, every run falling at a wall), and none of
# its runs falls on the flat before them: the warm start keeps its balance.
GAIT = dict(hip_lift=0.7, swing_knee=1.2)   # rad; the walk's 0.35, 0.7

# The walk's reward (sim/rewards.py walk) at the walk's weights: its pace, posture and progress;
# reaching the goal past both walls is the success rule (TARGET), not a term.
REWARD = ("walk", {})

# The target's run config: the walking targets' recipe (base.walking_target), episodes of 10 s: the
# 5.1-6.1 m to the goal take 6.1-7.4 s at the gait's 0.83 m/s. The warm-started walk under half
# assistance fell in none of its first 1M steps' episodes at the lowest walls but settled in only
# 13% of them, so stage 1 never raised the walls under tau_theta: success is the goal. The hurdles'
# target keeps control after them (hands_back False): tau_theta has no role for it.
TARGET = walking_target(GAIT, episode_length=600)

ARTIFACT = Artifact(
    name="hurdles", code=3, profile=profile, dimensions=dimensions, max_length=SPACING + THICKNESS,
    description="two 0.2 m walls, 1.5 m apart",
    paper={"sequence_failures": {"all": (36, 43), "without_jump": (41, 51)}},
    reward=REWARD, target=TARGET, setup=WALKING_SETUP)
