"""Terrain oracle: which artifact comes next, how far it is, and whether it is "detected".

The paper assumes an oracle terrain classifier that flags the next artifact when the robot is a
fixed distance from it. Ours reads the terrain's metadata: the next artifact is the first one whose
end is still ahead of the base; while the robot is on it the distance is 0. Each artifact's file
gives its detection distance (artifacts/base.py: 1.5 m, two walk strides, for all five); a number
passed to `read` overrides it for every artifact.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from mjx_setup import artifacts
from mjx_setup.sim import terrain as terrain_lib

DETECTION_DISTANCE = artifacts.DETECTION_DISTANCE
# By terrain code; flat ground is never detected.
DETECTION_BY_CODE = tuple(a.detection_distance if a.code != terrain_lib.FLAT else float("-inf")
                          for a in artifacts.ALL)


class OracleReading(NamedTuple):
  index: jax.Array      # () int, index of the next artifact (K when all are passed)
  kind: jax.Array       # () int terrain code (FLAT when all are passed)
  distance: jax.Array   # () m from the base to the artifact's start (0 on it, inf when none)
  detected: jax.Array   # () bool, distance <= detection distance
  passed: jax.Array     # (K,) bool, artifact k's end is behind the base


def read(terrain: terrain_lib.Terrain, base_x, detection_distance=None):
  """The reading at base x; `detection_distance` (m) overrides every artifact's own if given."""
  passed = terrain.artifact_end <= base_x
  ahead = ~passed & (terrain.artifact_type != terrain_lib.FLAT)
  k = terrain.artifact_type.shape[0]
  index = jnp.where(ahead.any(), jnp.argmax(ahead), k)
  safe = jnp.minimum(index, k - 1)
  kind = jnp.where(index < k, terrain.artifact_type[safe], terrain_lib.FLAT)
  distance = jnp.where(index < k, jnp.maximum(terrain.artifact_start[safe] - base_x, 0.0), jnp.inf)
  if detection_distance is None:
    detection_distance = jnp.asarray(DETECTION_BY_CODE, jnp.float32)[kind]
  return OracleReading(index=index, kind=kind, distance=distance,
                       detected=distance <= detection_distance, passed=passed)


def traversed(terrain: terrain_lib.Terrain, feet_x) -> jax.Array:
  """() bool: every foot point in `feet_x` is past the end of the artifact the robot last reached.

  That artifact is the last one whose start is behind the rearmost foot point (the first artifact
  while none is), so the answer stays true on the flat ground after an artifact until the next.
  """
  rear = jnp.min(feet_x)
  real = terrain.artifact_type != terrain_lib.FLAT
  reached = real & (terrain.artifact_start <= rear)
  last = jnp.where(reached.any(), terrain.artifact_type.shape[0] - 1 - jnp.argmax(reached[::-1]), 0)
  return real[last] & (rear >= terrain.artifact_end[last])
