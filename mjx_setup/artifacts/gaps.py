"""Gaps: two holes 0.1 + 0.3 d m wide (0.4 m at d = 1) with 0.8-1.2 m of floor between them.

The paper does not give its dimensions; ours are within one stride of a 1.2 m biped at d = 1.
"""
import jax
import jax.numpy as jnp

from mjx_setup.artifacts.base import Artifact, box

WIDTH = (0.1, 0.3)    # width = a + b d
FLOOR = (0.8, 1.2)    # floor between the two gaps, uniform


def dimensions(d):
  return dict(width=WIDTH[0] + WIDTH[1] * d)


def profile(key, d, x, y, grid):
  width = WIDTH[0] + WIDTH[1] * d
  floor = jax.random.uniform(key, (), minval=FLOOR[0], maxval=FLOOR[1])
  holes = box(x, 0.0, width) + box(x, width + floor, 2 * width + floor)
  return grid.z_low * holes[None, :] * jnp.ones((y.shape[0], 1)), 2 * width + floor


ARTIFACT = Artifact(
    name="gaps", code=2, profile=profile, dimensions=dimensions,
    max_length=2 * (WIDTH[0] + WIDTH[1]) + FLOOR[1], description="two gaps up to 0.4 m wide",
    paper={"sequence_failures": {"all": (52, 48), "without_jump": (74, 44)}})
