"""The jump: one block 0.5 d m high and 0.3 m long across the course (the paper's dimensions).

Its target follows an expert jump (jump_reference.py) and hands back to the walk once tau_theta
holds and that motion has run its course (phase 1, 1.6 s after the switch): at the first tau_theta
the robot is still landing and the walk policy fell from there in 92% of runs (docs/history.md,
"Jump target").
"""
import jax.numpy as jnp

from mjx_setup.artifacts.base import Artifact, box

HEIGHT, LENGTH = 0.5, 0.3


def dimensions(d):
  return dict(height=HEIGHT * d, length=LENGTH)


def profile(key, d, x, y, grid):
  del key, grid
  return HEIGHT * d * box(x, 0.0, LENGTH)[None, :] * jnp.ones((y.shape[0], 1)), jnp.asarray(LENGTH)


ARTIFACT = Artifact(
    name="jump", code=1, profile=profile, dimensions=dimensions, max_length=LENGTH,
    description="a 0.5 m block, 0.3 m long",
    hands_back=True, handback_phase=1.0,
    paper={"single": {"no_setup": (1.5, 51.3), "setup": (82.2, 96.1)},
           "sequence_failures": {"all": (782, 36)}})
