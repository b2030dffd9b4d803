"""Where the project's own files are: the shipped policies and the paths the shipped configs name.

Shipped configs and manifests name their files from the repository root ("assets/policies/walk/best"),
so the CLIs work from any working directory: a relative path that is not found from there is looked
up under the repository.
"""
from __future__ import annotations

import pathlib

REPO = pathlib.Path(__file__).resolve().parent.parent
ASSETS = REPO / "assets"
POLICIES = ASSETS / "policies"
# The checkpoint each shipped role is evaluated from, inside assets/policies/<role>_<artifact>/.
SHIPPED_CHECKPOINT = {"walk": "best", "target": "latest", "setup": "best"}


def locate(path) -> pathlib.Path:
  """`path` as given, or under the repository when it is relative and only exists there."""
  path = pathlib.Path(path)
  if path.is_absolute() or path.exists() or not (REPO / path).exists():
    return path
  return REPO / path


def shipped_path(role: str, terrain: str | None = None) -> pathlib.Path:
  """Where the shipped checkpoint of `role` (walk, target, setup) for `terrain` is, relative to the
  repository root (as configs name it), whether or not it exists."""
  if role not in SHIPPED_CHECKPOINT:
    raise ValueError(f"unknown role {role!r} (one of: {', '.join(SHIPPED_CHECKPOINT)})")
  name = "walk" if role == "walk" else f"{role}_{terrain}"
  return POLICIES.relative_to(REPO) / name / SHIPPED_CHECKPOINT[role]


def shipped(role: str, terrain: str | None = None) -> pathlib.Path:
  """shipped_path, checked: a role with no shipped policy raises a one-line error naming it."""
  path = shipped_path(role, terrain)
  if not (REPO / path).is_dir():
    shipped_names = sorted(p.name for p in POLICIES.iterdir() if p.is_dir()) if POLICIES.is_dir() else []
    raise FileNotFoundError(f"no shipped {role} policy for {terrain!r}: {path} is missing (shipped: "
                            f"{', '.join(shipped_names) or 'none'}); train one with train.py {role}"
                            + (f" --terrain {terrain}" if terrain else ""))
  return path
