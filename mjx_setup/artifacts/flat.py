"""Flat ground: the walk policy's terrain (and the run-up between artifacts in a sequence)."""
import jax.numpy as jnp

from mjx_setup.artifacts.base import Artifact


def profile(key, d, x, y, grid):
  del key, d, grid
  return jnp.zeros((y.shape[0], x.shape[0])), jnp.zeros(())


ARTIFACT = Artifact(name="flat", code=0, profile=profile, dimensions=lambda d: {}, max_length=0.0,
                    description="flat ground (the walk policy's terrain)")
