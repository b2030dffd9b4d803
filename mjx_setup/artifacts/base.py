"""What an artifact is: the data one file in this package declares (see __init__.py).

An artifact file defines `ARTIFACT = Artifact(...)`: its terrain (a height profile starting at
x = 0 for a difficulty d in [0, 1], and its documented dimensions), how the switching system
treats it (the oracle's detection distance, whether its target hands back to the walk), and the
paper's numbers for it. Profiles are pure jax functions of (key, d, x, y, grid), so a terrain of
any artifact is made inside jit and selected by type with a gather.
"""
from __future__ import annotations

import dataclasses
from typing import Callable, Optional

import jax.numpy as jnp

# The paper's oracle flags an artifact a fixed distance ahead; it does not give the distance. Ours
# for every artifact (docs/simulation.md, "Oracle"): two of the walk's strides.
DETECTION_DISTANCE = 1.5


def box(x, lo, hi):
  """1 where lo <= x < hi: the cells whose vertex lies on the artifact."""
  return ((x >= lo) & (x < hi)).astype(jnp.float32)


@dataclasses.dataclass(frozen=True)
class Artifact:
  """One terrain type; see the module docstring."""
  name: str
  code: int                 # its terrain code (Terrain.artifact_type); 0 is flat ground
  # (key, d, x (ncol,), y (nrow,), grid) -> (heights (nrow, ncol) relative to the flat ground at
  # z = 0, holes at grid.z_low; length in x), with x measured from the artifact's start.
  profile: Callable
  dimensions: Callable      # d -> {name: metres}, what the profile builds (tests and docs)
  max_length: float         # its longest x extent at any difficulty (m), for grid checks
  description: str          # one line for tables and --help
  detection_distance: float = DETECTION_DISTANCE   # m before its start the oracle flags it
  # Whether its target policy hands back to the walk once tau_theta holds (and its own expert
  # motion, if any, has reached `handback_phase`); else the target keeps control until the oracle
  # detects a different artifact (the paper: in sequences only the jump switches back).
  hands_back: bool = False
  handback_phase: float = 0.0
  # The paper's numbers for it, where it gives them: {"single": {"no_setup": (success %,
  # distance %), "setup": (...)}, "sequence_failures": {"all": (without setup, with setup),
  # "without_jump": (...)}}.
  paper: Optional[dict] = None
