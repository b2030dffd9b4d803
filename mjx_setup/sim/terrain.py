"""Heightfield terrains, generated inside jit from a PRNG key and a difficulty in [0, 1].

A terrain is a `Terrain` pytree: the heightfield heights in metres (nrow x ncol, rows along y,
columns along x, MuJoCo's layout) plus its artifacts' metadata (type, start x, end x) and the goal x.
Every env can carry its own terrain; its heights in MuJoCo's normalised `hfield_data`
(`to_hfield_data`) are made with them, once, and the env swaps them into the MJX model per env.

Layout (x is the direction of travel, the robot starts facing +x):
  * the flat ground is at z = 0; gaps and the space between stepping stones drop to `GridSpec.z_low`
    (a fall: the robot cannot recover from it);
  * single terrain: one artifact starting at `ARTIFACT_X0`; the robot starts 0 to 2.2 m before it
    (the paper's start distribution) and the goal is `GOAL_MARGIN` past its end; flat ground (the
    walk policy's terrain, on the wider `WALK_GRID`) has its goal `WALK_DISTANCE` past that point;
  * sequence: the five artifact types in a shuffled order, one per `SLOT_LENGTH` slot, each slot a
    flat run-up followed by the artifact.

Each artifact's geometry at difficulty d in [0, 1] is its file in mjx_setup/artifacts/ (the
paper gives only the jump block, 0.5 m high and 0.3 m long; the others are our choice for a 1.2 m
tall biped with 0.83 m legs and 0.2 m feet, in the spirit of the guided-curriculum terrains, Tidd
et al. 2020: hard at d = 1 but within one stride, and flat or nearly so at d = 0 so a curriculum can
start there). Vertical faces are as sharp as the grid allows: one cell (5 cm) between two levels.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjx_setup import artifacts as artifacts_lib

FLAT = artifacts_lib.FLAT.code
TERRAIN_NAMES = tuple(a.name for a in artifacts_lib.ALL)   # by code: flat first
ARTIFACT_TYPES = tuple(a.code for a in artifacts_lib.ARTIFACTS)
SEQUENCE = "sequence"

ARTIFACT_X0 = 3.0   # start x of the (first) artifact
SLOT_LENGTH = 6.0   # x distance between consecutive artifact starts in a sequence
GOAL_MARGIN = 3.0   # "several metres past the artifact"
START_X_RANGE = (0.0, 2.2)   # paper: start x ~ U(0, 2.2) m before the artifact


@dataclasses.dataclass(frozen=True)
class GridSpec:
  """Static shape of the heightfield: fixed per compiled model."""
  length: float = 13.0   # x extent (m)
  width: float = 5.0     # y extent (m), centred on y = 0
  cell: float = 0.05     # cell size (m), both axes
  x_min: float = -1.0    # x of the first column
  z_low: float = -1.0    # lowest representable height (bottom of gaps)
  z_high: float = 1.0    # highest representable height

  def __post_init__(self):
    if not 0.0 < self.cell <= 0.05:
      raise ValueError(f"GridSpec.cell must be in (0, 0.05] m, got {self.cell}")
    for name in ("length", "width"):
      value = getattr(self, name)
      if value <= 0 or abs(value / self.cell - round(value / self.cell)) > 1e-6:
        raise ValueError(f"GridSpec.{name}={value} must be a positive multiple of cell={self.cell}")
    if not self.z_low < 0.0 < self.z_high:
      raise ValueError(f"GridSpec needs z_low < 0 < z_high, got {self.z_low}, {self.z_high}")

  @property
  def ncol(self) -> int:
    return int(round(self.length / self.cell)) + 1

  @property
  def nrow(self) -> int:
    return int(round(self.width / self.cell)) + 1

  @property
  def x_max(self) -> float:
    return self.x_min + self.length

  def xs(self) -> np.ndarray:
    return self.x_min + self.cell * np.arange(self.ncol)

  def ys(self) -> np.ndarray:
    return -self.width / 2 + self.cell * np.arange(self.nrow)


SINGLE_GRID = GridSpec()
# Every artifact once, one per slot, then the goal (and 2 m to spare): 37 m for the five.
SEQUENCE_GRID = GridSpec(length=float(np.ceil(
    ARTIFACT_X0 + (len(ARTIFACT_TYPES) - 1) * SLOT_LENGTH
    + max(a.max_length for a in artifacts_lib.ARTIFACTS) + GOAL_MARGIN + 2.0 + 1.0)))
# Flat walking: the goal is WALK_DISTANCE past ARTIFACT_X0 (10-12.2 m from the paper's starts). The
# field holds a whole 20 s training episode: a walker at 0.85 m/s covers 17 m, keeping its start
# heading (the state has no yaw; |yaw| <= 0.3) it drifts up to 5 m sideways. On the earlier
# 17 m x 10 m field nearly every training episode ended by walking off its end or side after the
# goal, counted as a fall (fell 95-99% beside 60-70% success).
WALK_DISTANCE = 10.0
WALK_GRID = GridSpec(length=22.0, width=12.0)


def grid_for(terrain: str, width: float = 0.0) -> GridSpec:
  """The terrain's field; `width` > 0 (m) replaces its width (the paper gives none)."""
  grid = SEQUENCE_GRID if terrain == SEQUENCE else (WALK_GRID if terrain == TERRAIN_NAMES[FLAT]
                                                    else SINGLE_GRID)
  return dataclasses.replace(grid, width=float(width)) if width else grid


@struct.dataclass
class Terrain:
  heights: jax.Array         # (nrow, ncol) metres
  artifact_type: jax.Array   # (K,) int32 codes from TERRAIN_NAMES
  artifact_start: jax.Array  # (K,) x where the artifact begins
  artifact_end: jax.Array    # (K,) x where it ends
  goal_x: jax.Array          # () x the robot must reach
  difficulty: jax.Array      # () the difficulty it was made with
  # (nrow * ncol,) the heights as MuJoCo's hfield_data (to_hfield_data). Made once with them: built
  # from the heights inside the step, they cost a copy of the batch's terrains every control step
  # (43 vs 38 ms per control step of 256 envs' physics).
  hfield: jax.Array


def terrain_code(name: str) -> int:
  """Integer code of a terrain name, with a clear error for unknown names."""
  if name not in TERRAIN_NAMES:
    raise ValueError(f"unknown terrain {name!r}; expected one of {TERRAIN_NAMES + (SEQUENCE,)}")
  return TERRAIN_NAMES.index(name)


def check_difficulty(difficulty) -> None:
  """Raises on a concrete difficulty outside [0, 1] (traced values are clipped instead)."""
  if isinstance(difficulty, jax.core.Tracer):
    return
  d = np.asarray(difficulty)
  if not np.all(np.isfinite(d)) or np.any(d < 0.0) or np.any(d > 1.0):
    raise ValueError(f"difficulty must be in [0, 1], got {difficulty!r}")


def artifact_dimensions(kind: int, difficulty: float) -> dict:
  """The documented dimensions of an artifact type at a difficulty (for tests and docs)."""
  return artifacts_lib.ALL[kind].dimensions(float(difficulty))


def _profiles(key, d, x, y, grid: GridSpec):
  """Height contribution and length of every artifact type starting at x = 0.

  Returns heights (A, nrow, ncol) and lengths (A,), one entry per ARTIFACT_TYPES, so a
  jit-compatible selection by type is a gather. Heights are relative to the flat ground (0).
  """
  made = [a.profile(jax.random.fold_in(key, a.code), d, x, y, grid) for a in artifacts_lib.ARTIFACTS]
  return jnp.stack([h for h, _ in made]), jnp.stack([jnp.asarray(n, jnp.float32) for _, n in made])


def _build(key, kinds, difficulty, grid: GridSpec) -> Terrain:
  """Heights of a terrain with `kinds[k]` (a code in ARTIFACT_TYPES or FLAT) in slot k."""
  d = jnp.clip(jnp.asarray(difficulty, jnp.float32), 0.0, 1.0)
  xs = jnp.asarray(grid.xs(), jnp.float32)
  ys = jnp.asarray(grid.ys(), jnp.float32)
  heights = jnp.zeros((grid.nrow, grid.ncol), jnp.float32)
  starts, ends = [], []
  keys = jax.random.split(key, len(kinds))
  for slot, kind in enumerate(kinds):
    x0 = ARTIFACT_X0 + slot * SLOT_LENGTH
    # +1e-4: vertices that sit on an edge in exact arithmetic fall on the same side every time.
    profiles, lengths = _profiles(keys[slot], d, xs - x0 + 1e-4, ys, grid)
    index = jnp.clip(kind - 1, 0, len(ARTIFACT_TYPES) - 1)
    is_artifact = kind != FLAT
    heights = heights + jnp.where(is_artifact, profiles[index], 0.0)
    starts.append(jnp.asarray(x0, jnp.float32))
    ends.append(x0 + jnp.where(is_artifact, lengths[index], 0.0))
  ends = jnp.stack(ends)
  heights = jnp.clip(heights, grid.z_low, grid.z_high)
  return Terrain(heights=heights, artifact_type=jnp.asarray(kinds, jnp.int32),
                 artifact_start=jnp.stack(starts), artifact_end=ends,
                 goal_x=ends[-1] + GOAL_MARGIN, difficulty=d, hfield=to_hfield_data(heights, grid))


def make_single(key, kind, difficulty, grid: GridSpec = SINGLE_GRID) -> Terrain:
  """One artifact of `kind` (a code, may be traced; FLAT gives flat ground) at ARTIFACT_X0."""
  check_difficulty(difficulty)
  if not isinstance(kind, jax.core.Tracer) and int(kind) not in range(len(TERRAIN_NAMES)):
    raise ValueError(f"unknown terrain code {kind!r}; expected 0..{len(TERRAIN_NAMES) - 1}")
  _check_fits(grid, 1)
  kind = jnp.asarray(kind, jnp.int32)
  terrain = _build(key, [kind], difficulty, grid)
  goal_x = jnp.where(kind == FLAT, ARTIFACT_X0 + WALK_DISTANCE, terrain.goal_x)
  return terrain.replace(goal_x=goal_x.astype(terrain.goal_x.dtype))


def make_sequence(key, difficulty, grid: GridSpec = SEQUENCE_GRID,
                  types: Sequence[int] = ARTIFACT_TYPES) -> Terrain:
  """The artifact `types` (default: all five) once each, in an order shuffled by `key`."""
  check_difficulty(difficulty)
  bad = [t for t in types if t not in ARTIFACT_TYPES]
  if bad or not types:
    raise ValueError(f"sequence types must be artifact codes {ARTIFACT_TYPES}, got {tuple(types)}")
  _check_fits(grid, len(types))
  k_order, k_build = jax.random.split(key)
  order = jax.random.permutation(k_order, jnp.asarray(types, jnp.int32))
  return _build(k_build, [order[i] for i in range(len(types))], difficulty, grid)


def make(key, terrain: str, difficulty, grid: GridSpec | None = None) -> Terrain:
  """Terrain by name: one of TERRAIN_NAMES or "sequence"."""
  if terrain == SEQUENCE:
    return make_sequence(key, difficulty, grid or SEQUENCE_GRID)
  return make_single(key, terrain_code(terrain), difficulty, grid or grid_for(terrain))


def _check_fits(grid: GridSpec, slots: int):
  longest = max(a.max_length for a in artifacts_lib.ARTIFACTS)
  needed = ARTIFACT_X0 + (slots - 1) * SLOT_LENGTH + longest + GOAL_MARGIN + 2.0
  if grid.x_max < needed or grid.x_min > -0.5:
    raise ValueError(f"GridSpec x range [{grid.x_min}, {grid.x_max}] too short for {slots} "
                     f"artifact slot(s): need [-0.5, {needed}]")


def to_hfield_data(heights: jax.Array, grid: GridSpec) -> jax.Array:
  """MuJoCo's normalised, flattened hfield_data (row-major, values in [0, 1])."""
  return ((heights - grid.z_low) / (grid.z_high - grid.z_low)).reshape(-1)


def height_at(heights: jax.Array, grid: GridSpec, x, y):
  """Terrain surface height at world (x, y): MuJoCo's two triangles per cell.

  MuJoCo splits cell (r, c) along the diagonal from vertex (r, c) to (r + 1, c + 1). Points off the
  grid are clamped to its border.
  """
  u = jnp.clip((x - grid.x_min) / grid.cell, 0.0, grid.ncol - 1 - 1e-4)
  v = jnp.clip((y + grid.width / 2) / grid.cell, 0.0, grid.nrow - 1 - 1e-4)
  c, r = jnp.floor(u).astype(jnp.int32), jnp.floor(v).astype(jnp.int32)
  fu, fv = u - c, v - r
  h00 = heights[r, c]
  h11 = heights[r + 1, c + 1]
  h01 = heights[r, c + 1]      # +x neighbour
  h10 = heights[r + 1, c]      # +y neighbour
  lower = fu >= fv             # triangle (r,c), (r,c+1), (r+1,c+1)
  return jnp.where(lower, h00 + fu * (h01 - h00) + fv * (h11 - h01),
                   h00 + fv * (h10 - h00) + fu * (h11 - h10))
