"""The terrain artifacts, one file each: adding an artifact means adding a file here that defines
`ARTIFACT = base.Artifact(...)` with the next free code (and training its policies).

`ALL` holds them by code (flat first, code 0); `ARTIFACTS` the ones a robot must traverse (every
entry but flat), in code order; `get(name)` looks one up with a one-line error.
"""
from __future__ import annotations

import importlib
import pkgutil

from mjx_setup.artifacts.base import Artifact, DETECTION_DISTANCE, Keyframes, box  # noqa: F401


def _discover() -> tuple:
  found = []
  for module in pkgutil.iter_modules(__path__):
    if module.name != "base":
      found.append(importlib.import_module(f"{__name__}.{module.name}").ARTIFACT)
  found.sort(key=lambda a: a.code)
  codes = [a.code for a in found]
  if codes != list(range(len(found))):
    raise ImportError(f"artifact codes must be 0..{len(found) - 1} with no repeats, got "
                      f"{dict(zip((a.name for a in found), codes))}")
  return tuple(found)


ALL = _discover()
FLAT = ALL[0]
ARTIFACTS = ALL[1:]
NAMES = tuple(a.name for a in ARTIFACTS)


def get(name: str) -> Artifact:
  """The artifact called `name` (flat included), or a one-line error listing the known ones."""
  for artifact in ALL:
    if artifact.name == name:
      return artifact
  raise ValueError(f"unknown artifact {name!r}; expected one of {', '.join(a.name for a in ALL)}")
