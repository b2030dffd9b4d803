"""Policy checkpoints: `(normalizer, policy, value)` params with orbax, plus a JSON manifest.

Layout of a checkpoint directory:
  params/        orbax PyTree checkpoint of {"normalizer", "policy", "value"}
  manifest.json  config, seed, env steps, wall-clock, metrics, git revision

Writes are atomic: everything goes to a sibling temporary directory that is renamed over the old
one only when complete (a kill during a write leaves the previous checkpoint loadable).
"""
from __future__ import annotations

import json
import os
import re
import pathlib
import shutil
import subprocess
import time
from typing import Any, Optional

import jax
import numpy as np
import orbax.checkpoint as ocp

from mjx_setup import paths

MANIFEST = "manifest.json"
PARAMS = "params"


class CheckpointError(ValueError):
  """A checkpoint is missing, corrupt, or does not fit the expected shapes."""


def git_revision(cwd: Optional[pathlib.Path] = None) -> str:
  try:
    out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True,
                         cwd=cwd or pathlib.Path(__file__).resolve().parent)
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True, cwd=cwd or pathlib.Path(__file__).resolve().parent)
    return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
  except (OSError, subprocess.CalledProcessError):
    return "unknown"


def save(path, params, manifest: dict) -> pathlib.Path:
  """Atomically writes params = (normalizer, policy, value) and the manifest to `path`."""
  path = pathlib.Path(path).resolve()
  normalizer, policy, value = params
  tree = jax.device_get({"normalizer": normalizer, "policy": policy, "value": value})
  tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}-{time.time_ns()}")
  tmp.mkdir(parents=True)
  try:
    with ocp.PyTreeCheckpointer() as checkpointer:
      checkpointer.save(tmp / PARAMS, tree)
    manifest = {**manifest, "saved_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2, default=_json_default))
    old = path.with_name(f".{path.name}.old-{os.getpid()}-{time.time_ns()}")
    if path.exists():
      path.rename(old)
    tmp.rename(path)
    shutil.rmtree(old, ignore_errors=True)
  finally:
    shutil.rmtree(tmp, ignore_errors=True)
  return path


def read_manifest(path) -> dict:
  path = paths.locate(path)
  file = path / MANIFEST
  if not file.is_file():
    raise CheckpointError(f"no checkpoint at {path}: {file} is missing")
  try:
    return json.loads(file.read_text())
  except json.JSONDecodeError as e:
    raise CheckpointError(f"corrupt checkpoint manifest {file}: {e}") from e


def setup_manifest(checkpoint, terrain: str) -> dict:
  """The manifest of `checkpoint`, checked to hold a setup policy for `terrain` (a one-line error
  naming what it holds otherwise)."""
  manifest = read_manifest(checkpoint)
  cfg = manifest.get("config", {})
  if cfg.get("kind") != "setup" or cfg.get("terrain") != terrain:
    raise ValueError(f"{checkpoint} holds a {cfg.get('kind', 'walk')} policy for "
                     f"{cfg.get('terrain')!r}, not a setup policy for {terrain!r}")
  return manifest


def frozen_target(setup_checkpoint) -> str:
  """The target checkpoint a setup policy was trained against (its config's), checked to hold the
  policy it was trained with still (the env steps and revision its manifest recorded): a target
  retrained in place would pair the setup policy with one it never saw (the paper's protocol
  freezes the target)."""
  manifest = read_manifest(setup_checkpoint)
  target = manifest["config"]["target_checkpoint"]
  frozen = (manifest.get("frozen_policies") or {}).get("target")
  if frozen:
    now = read_manifest(target)
    trained, held = ((m.get("env_steps"), m.get("git_revision")) for m in (frozen, now))
    if trained != held:
      raise CheckpointError(f"{setup_checkpoint} was trained against {target} at {trained[0]} env "
                            f"steps (git {str(trained[1])[:8]}), which now holds {held[0]} (git "
                            f"{str(held[1])[:8]}): name the target it was trained with, or retrain it")
  return target


def record(path, key: str, value) -> None:
  """Sets manifest[key] = value in a checkpoint (e.g. its evaluation results), atomically."""
  path = paths.locate(path)
  manifest = read_manifest(path)
  manifest[key] = value
  tmp = path / f".{MANIFEST}.tmp-{os.getpid()}"
  tmp.write_text(json.dumps(manifest, indent=2, default=_json_default))
  os.replace(tmp, path / MANIFEST)


def load(path, like: Optional[Any] = None):
  """Loads (normalizer, policy, value). With `like` (params of the expected network), every leaf's
  shape must match: a mismatch raises CheckpointError naming the file and the leaf."""
  path = paths.locate(path)
  read_manifest(path)
  target = path / PARAMS
  if not target.is_dir():
    raise CheckpointError(f"no checkpoint params at {target}")
  try:
    with ocp.PyTreeCheckpointer() as checkpointer:
      tree = checkpointer.restore(target.resolve())
  except Exception as e:  # orbax raises many types for a damaged directory
    raise CheckpointError(f"corrupt checkpoint {target}: {type(e).__name__}: {e}") from e
  params = (tree["normalizer"], tree["policy"], tree["value"])
  if like is not None:
    params = _match(params, like, target)
  return params


def _match(params, like, where):
  """Puts the restored leaves into the structure of `like`, checking every shape."""
  out = []
  for name, got, want in zip(("normalizer", "policy", "value"), params, like):
    got_flat = {_loose_key(k): v for k, v in jax.tree_util.tree_flatten_with_path(got)[0]}
    leaves = []
    for key_path, leaf in jax.tree_util.tree_flatten_with_path(want)[0]:
      key = _loose_key(key_path)
      if key not in got_flat:
        raise CheckpointError(f"checkpoint {where} has no {name}/{key} "
                              f"(the config expects shape {np.shape(leaf)})")
      value = np.asarray(got_flat[key])
      if value.shape != np.shape(leaf):
        raise CheckpointError(f"checkpoint {where}: {name}/{key} has shape {value.shape}, the "
                              f"config expects {np.shape(leaf)}")
      if isinstance(leaf, (int, float)):   # a Python scalar stays one (the normalizer's std_eps):
        leaves.append(type(leaf)(value))     # restored params keep the fresh ones' jit signature
      else:
        leaves.append(jax.numpy.asarray(value, dtype=np.asarray(leaf).dtype))
    out.append(jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(want), leaves))
  return tuple(out)


def _loose_key(key_path) -> str:
  """A key path as "a/b/c", whatever the containers: orbax restores dataclasses as dicts."""
  return "/".join(re.findall(r"[A-Za-z0-9_]+", jax.tree_util.keystr(key_path)))


def _json_default(obj):
  if isinstance(obj, (np.integer,)):
    return int(obj)
  if isinstance(obj, (np.floating,)):
    return float(obj)
  if isinstance(obj, np.ndarray):
    return obj.tolist()
  if hasattr(obj, "to_dict"):
    return obj.to_dict()
  return str(obj)
