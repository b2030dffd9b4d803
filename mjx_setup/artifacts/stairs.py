"""Stairs: 4 steps up, a 0.9 m landing, 4 steps down; rise 0.05 + 0.12 d m (0.17 m, a building
stair, at d = 1), tread 0.35 m (ours)."""
import jax.numpy as jnp

from mjx_setup.artifacts.base import Artifact, box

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


ARTIFACT = Artifact(
    name="stairs", code=4, profile=profile, dimensions=dimensions, max_length=LENGTH,
    description="4 steps up and down, 0.17 m rise",
    paper={"sequence_failures": {"all": (31, 65), "without_jump": (64, 49)}})
