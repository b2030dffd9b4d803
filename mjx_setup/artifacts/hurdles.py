"""Hurdles: two walls 0.1 m thick, 0.05 + 0.15 d m high (0.2 m at d = 1), 1.5 m apart (ours)."""
import jax.numpy as jnp

from mjx_setup.artifacts.base import Artifact, box

HEIGHT = (0.05, 0.15)
THICKNESS, SPACING = 0.1, 1.5


def dimensions(d):
  return dict(height=HEIGHT[0] + HEIGHT[1] * d, thickness=THICKNESS)


def profile(key, d, x, y, grid):
  del key, grid
  walls = box(x, 0.0, THICKNESS) + box(x, SPACING, SPACING + THICKNESS)
  height = HEIGHT[0] + HEIGHT[1] * d
  return height * walls[None, :] * jnp.ones((y.shape[0], 1)), jnp.asarray(SPACING + THICKNESS)


ARTIFACT = Artifact(
    name="hurdles", code=3, profile=profile, dimensions=dimensions, max_length=SPACING + THICKNESS,
    description="two 0.2 m walls, 1.5 m apart",
    paper={"sequence_failures": {"all": (36, 43), "without_jump": (41, 51)}})
