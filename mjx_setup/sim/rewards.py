"""Rewards as named, pluggable functions: `fn(inputs, params) -> (reward, {term: value})`.

The env picks one by name (`config.reward.name`) with its weights (`config.reward.params`), so a
policy's reward is data in its config. A target policy's reward is named after its artifact, whose
file says which term function here it uses and with what weights. Every term is returned
separately and logged as a metric.
"""
from __future__ import annotations

from typing import Callable, Dict, NamedTuple, Tuple

import jax
import jax.numpy as jnp
import ml_collections

from mjx_setup import artifacts
from mjx_setup.sim import reference
from mjx_setup.sim import robot_state


class RewardInputs(NamedTuple):
  state: jax.Array        # (51,) robot state after the step
  prev_state: jax.Array   # (51,) robot state before the step
  action: jax.Array       # (12,) normalised torques in [-1, 1]
  base_x: jax.Array       # () base x after the step
  prev_base_x: jax.Array  # () base x before the step
  dt: float               # control period (s)
  fell: jax.Array         # () bool, the step ended in a fall
  ref_joints: jax.Array   # (12,) the expert motion's joint angles now (reference.joint_targets)
  base_z: jax.Array = 0.0      # () world z of the torso frame after the step
  ref_height: jax.Array = 0.0  # () the expert motion's base height now (reference.base_targets)
  ref_speed: jax.Array = 0.0   # () the expert motion's forward speed now
  tau_theta: jax.Array = False  # () bool, the target policy's termination holds (env.tau_theta)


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


def walk_params() -> ml_collections.ConfigDict:
  ref = reference.default_params()
  return ml_collections.ConfigDict(dict(
      pose=0.5,            # follow the expert motion: exp(-pose_scale * sum of squared joint errors)
      pose_scale=2.0,      #   DeepMimic's pose term; 0.35 rad RMS error halves it
      forward=1.0,         # world-x progress speed / reference speed, capped at 1: the task itself
      speed=reference.speed(ref),
      velocity=0.3,        # exp(-((v - speed) / velocity_tol)^2): walk at the reference pace, no faster
      velocity_tol=0.25,   #   m/s
      # Posture terms are wide (a gradient even far off) and weighted like the pose term: with
      # narrow ones the assisted policy leaned back and sank into a crouch that the assistance
      # hid, and fell (base < 0.6 m) once it faded.
      upright=0.5,         # exp(-(pitch^2 + roll^2) / upright_tol^2): the torso stays level
      upright_tol=0.3,     #   rad
      height=0.5,          # exp(-((h - base_height) / height_tol)^2): no crouching walk
      base_height=ref.base_height,
      height_tol=0.15,     #   m
      alive=0.2,           # per step not fallen: falling forfeits all later rewards too
      effort=0.02,         # mean squared normalised torque: smooth, cheap motion
      lateral=0.1,         # |sideways speed| (m/s): walk straight along the heading
      yaw_rate=0.05,       # |yaw rate| (rad/s): hold the start heading (the state has no yaw)
  ))


def _motion_measures(inputs: RewardInputs):
  """(progress speed, v_x, v_y, squared joint error from the expert, pitch^2 + roll^2)."""
  s = robot_state.SLICES
  state = inputs.state
  progress_speed = (inputs.base_x - inputs.prev_base_x) / inputs.dt
  vx, vy = state[s["lin_vel"]][0], state[s["lin_vel"]][1]
  pose_error = jnp.sum(jnp.square(state[s["joint_pos"]] - inputs.ref_joints))
  tilt = jnp.square(state[s["pitch"]]) + jnp.square(state[s["roll"]])
  return progress_speed, vx, vy, pose_error, tilt


def walk(inputs: RewardInputs, params) -> Tuple[jax.Array, Dict[str, jax.Array]]:
  """The walk policy's reward: expert-motion tracking + progress + posture - effort."""
  progress_speed, vx, vy, pose_error, tilt = _motion_measures(inputs)
  s, state = robot_state.SLICES, inputs.state
  terms = dict(
      pose=params.pose * jnp.exp(-params.pose_scale * pose_error),
      forward=params.forward * jnp.minimum(progress_speed / params.speed, 1.0),
      velocity=params.velocity * jnp.exp(-jnp.square((vx - params.speed) / params.velocity_tol)),
      upright=params.upright * jnp.exp(-tilt / params.upright_tol ** 2),
      height=params.height * jnp.exp(-jnp.square((state[s["height"]] - params.base_height)
                                                 / params.height_tol)),
      alive=params.alive * (1.0 - inputs.fell.astype(jnp.float32)),
      effort=-params.effort * jnp.mean(jnp.square(inputs.action)),
      lateral=-params.lateral * jnp.abs(vy),
      yaw_rate=-params.yaw_rate * jnp.abs(state[s["ang_vel"]][2]),
  )
  return sum(terms.values()), terms


def expert_motion(inputs: RewardInputs, params) -> Tuple[jax.Array, Dict[str, jax.Array]]:
  """A target policy's "original" reward: tracking its artifact's expert motion (joints, base
  height and speed) + progress + posture + landing (tau_theta) - effort. The weights are the
  artifact's (its file's `reward`); the setup-policy rewards evaluate it on any state."""
  progress_speed, vx, vy, pose_error, tilt = _motion_measures(inputs)
  terms = dict(
      pose=params.pose * jnp.exp(-params.pose_scale * pose_error),
      base_height=params.base_height * jnp.exp(
          -jnp.square((inputs.base_z - inputs.ref_height) / params.height_tol)),
      velocity=params.velocity * jnp.exp(-jnp.square((vx - inputs.ref_speed) / params.velocity_tol)),
      forward=params.forward * jnp.minimum(progress_speed, params.max_speed),
      upright=params.upright * jnp.exp(-tilt / params.upright_tol ** 2),
      alive=params.alive * (1.0 - jnp.asarray(inputs.fell, jnp.float32)),
      landed=params.landed * jnp.asarray(inputs.tau_theta, jnp.float32),
      effort=-params.effort * jnp.mean(jnp.square(inputs.action)),
      lateral=-params.lateral * jnp.abs(vy),
  )
  return sum(terms.values()), terms


REWARDS: Dict[str, Tuple[RewardFn, Callable[[], ml_collections.ConfigDict]]] = {
    "progress": (progress, progress_params),
    "walk": (walk, walk_params),
}
# Term functions an artifact's target reward may name (artifacts/base.py `reward`), each with the
# weights its file's overrides apply to ({} where the file gives them all).
TERMS: Dict[str, Tuple[RewardFn, Callable[[], ml_collections.ConfigDict]]] = {
    "expert_motion": (expert_motion, ml_collections.ConfigDict),
    "walk": (walk, walk_params),
}


def names() -> tuple:
  """Every reward name: the named rewards, then each artifact with a target reward."""
  return (*REWARDS, *(a.name for a in artifacts.ALL if a.reward is not None))


def get(name: str) -> Tuple[RewardFn, Callable[[], ml_collections.ConfigDict]]:
  """(reward function, its default weights) of `name`: a named reward, or an artifact's name for
  its target's reward (the term function its file names, its file's weights over that term's)."""
  if name in REWARDS:
    return REWARDS[name]
  if name not in names():
    raise ValueError(f"unknown reward {name!r}; expected one of {', '.join(names())}")
  term, weights = artifacts.get(name).reward
  if term not in TERMS:
    raise ValueError(f"artifact {name!r} names reward terms {term!r}; expected one of {sorted(TERMS)}")
  fn, defaults = TERMS[term]
  known = set(defaults().keys())
  if known and not set(weights) <= known:
    raise ValueError(f"artifact {name!r} sets unknown {term} reward weight(s) "
                     f"{sorted(set(weights) - known)}")

  def params():
    out = defaults()
    out.update(dict(weights))
    return out
  return fn, params
