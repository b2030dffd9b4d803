"""Rewards as named, pluggable functions: `fn(inputs, params) -> (reward, {term: value})`.

The env picks one by name (`config.reward.name`) with its weights (`config.reward.params`), so a
policy's reward is data in its config. Every term is returned separately and logged as a metric.
"""
from __future__ import annotations

from typing import Callable, Dict, NamedTuple, Tuple

import jax
import jax.numpy as jnp
import ml_collections


class RewardInputs(NamedTuple):
  state: jax.Array        # (51,) robot state after the step
  prev_state: jax.Array   # (51,) robot state before the step
  action: jax.Array       # (12,) normalised torques in [-1, 1]
  base_x: jax.Array       # () base x after the step
  prev_base_x: jax.Array  # () base x before the step
  dt: float               # control period (s)
  fell: jax.Array         # () bool, the step ended in a fall


RewardFn = Callable[[RewardInputs, ml_collections.ConfigDict], Tuple[jax.Array, Dict[str, jax.Array]]]


def progress_params() -> ml_collections.ConfigDict:
  return ml_collections.ConfigDict(dict(
      forward=1.0,      # weight on forward speed (m/s), capped below: progress, not sprinting
      max_speed=1.0,    # m/s
      alive=1.0,        # per step upright: staying up is the first thing to learn
      effort=0.01,      # on the mean squared normalised torque: smooth, cheap motion
  ))


def progress(inputs: RewardInputs, params) -> Tuple[jax.Array, Dict[str, jax.Array]]:
  """Forward progress + alive - effort: a simple task reward (the walk reward builds on it)."""
  speed = (inputs.base_x - inputs.prev_base_x) / inputs.dt
  terms = dict(
      forward=params.forward * jnp.minimum(speed, params.max_speed),
      alive=params.alive * (1.0 - inputs.fell.astype(jnp.float32)),
      effort=-params.effort * jnp.mean(jnp.square(inputs.action)),
  )
  return sum(terms.values()), terms


REWARDS: Dict[str, Tuple[RewardFn, Callable[[], ml_collections.ConfigDict]]] = {
    "progress": (progress, progress_params),
}


def get(name: str) -> Tuple[RewardFn, Callable[[], ml_collections.ConfigDict]]:
  if name not in REWARDS:
    raise ValueError(f"unknown reward {name!r}; expected one of {sorted(REWARDS)}")
  return REWARDS[name]
