"""The expert walking motion: a hand-designed periodic gait (joint angles and base motion by phase).

The paper's walk policy learns to follow "a simple hand-designed walking trajectory" (Tidd 2020).
Ours is a sagittal-plane gait of period `period`: the gait phase p in [0, 1) runs on its own clock,
the right leg swings in [0, 0.5) and the left in [0.5, 1). Within a half cycle u in [0, 1):

  stance hip_y  = -hip_amplitude * cos(pi u)              front (-) to back (+), the body rolls over
  swing  hip_y  = +hip_amplitude * cos(pi u) - hip_lift * sin(pi u)   back to front, thigh raised
  knee          = stance_knee + swing_knee * sin(pi u)  (swing leg; the stance leg keeps stance_knee)
  ankle_y       = -(hip_y + knee)                        keeps the sole parallel to the ground
  hip_x, hip_z, ankle_x = 0

The step length is 2 * leg * sin(hip_amplitude) and one step takes period / 2, which gives the
reference forward speed `speed`. The env snaps the clock to the start of a half cycle when the
robot's swing flag flips (the swing foot touched down), so the reference stays in step with the
robot's own footfalls, which the policy observes through its swing flags and contacts.

`motion(params)` picks an expert motion by `params.motion`: this gait ("walk"), or the keyframe
motion of the artifact of that name (its file's `motion`, played by keyframes.py); both have
`joint_targets`, `advance` and `base_targets`, so the env, the rewards, the assistance and the C
replay do not care which.
"""
from __future__ import annotations

import functools
import sys

import jax.numpy as jnp
import ml_collections
import numpy as np

from mjx_setup import artifacts
from mjx_setup.sim import keyframes
from mjx_setup.sim import robot

LEG_LENGTH = 0.83   # hip to sole (m): thigh 0.4 + shin 0.43
HEIGHT_ABOVE_TERRAIN = True   # base_targets' height is above the terrain under the robot


def default_params() -> ml_collections.ConfigDict:
  return ml_collections.ConfigDict(dict(
      motion="walk",
      period=0.8,           # s per stride (two steps): an unhurried human-like cadence
      hip_amplitude=0.2,    # rad: 0.33 m steps with 0.83 m legs
      hip_lift=0.35,        # rad of extra thigh flexion mid-swing (foot clearance)
      swing_knee=0.7,       # rad of knee flexion mid-swing (foot clearance)
      stance_knee=0.15,     # rad: a slightly bent stance knee absorbs touchdown
      base_height=0.98,     # m: torso height above the ground with these stance angles
  ))


def speed(params) -> float:
  """Reference forward speed (m/s): one step length per half period."""
  return 2.0 * LEG_LENGTH * float(np.sin(params.hip_amplitude)) / (0.5 * params.period)


def base_targets(phase, params):
  """(base height above the ground (m), forward speed (m/s)) of the gait: constant."""
  return jnp.full_like(phase, params.base_height), jnp.full_like(phase, speed(params))


def motion(params):
  """The expert motion `params` describe: this module (the gait), or an artifact's keyframes."""
  return _motion(params.get("motion", "walk"))   # configs from before keyframe motions: no name


MOTION_NAMES = ("walk", *(a.name for a in artifacts.ALL if a.motion is not None))


@functools.lru_cache(maxsize=None)
def _motion(name: str):
  if name == "walk":
    return sys.modules[__name__]
  if name not in MOTION_NAMES:
    raise ValueError(f"unknown expert motion {name!r}; expected one of {', '.join(MOTION_NAMES)}")
  return keyframes.KeyframeMotion(artifacts.get(name).motion)


def motion_params(name: str) -> ml_collections.ConfigDict:
  """The env config's `reference` for the expert motion `name` (MOTION_NAMES)."""
  if name == "walk":
    return default_params()
  _motion(name)   # the error for an unknown name
  return keyframes.default_params(name, artifacts.get(name).motion)


def stance(params):
  """(12,) the gait's joint angles with its swing taken out (hip_amplitude, hip_lift and swing_knee
  zero): both legs in the stance pose, standing. The gait is linear in those three, so
  stance + g * (joint_targets(p) - stance) is the gait with its swing scaled by g."""
  still = params.copy_and_resolve_references()
  still.hip_amplitude = still.hip_lift = still.swing_knee = 0.0
  return joint_targets(jnp.zeros(()), still)


def _leg(u, swing: bool, params):
  """(hip_y, knee, ankle_y) of one leg at half-cycle progress u in [0, 1)."""
  c, s = jnp.cos(jnp.pi * u), jnp.sin(jnp.pi * u)
  if swing:
    hip = params.hip_amplitude * c - params.hip_lift * s
    knee = params.stance_knee + params.swing_knee * s
  else:
    hip = -params.hip_amplitude * c
    knee = jnp.full_like(u, params.stance_knee)
  return hip, knee, -(hip + knee)


def joint_targets(phase, params):
  """(12,) reference joint angles at gait phase `phase` in [0, 1), in robot.JOINTS order."""
  right_swings = phase < 0.5
  u = jnp.where(right_swings, phase, phase - 0.5) * 2.0
  zero = jnp.zeros_like(u)
  swing, stance = _leg(u, True, params), _leg(u, False, params)
  legs = []
  for is_swing in (right_swings, ~right_swings):
    hip, knee, ankle = (jnp.where(is_swing, a, b) for a, b in zip(swing, stance))
    legs.append(jnp.stack([zero, hip, zero, knee, zero, ankle]))   # hip_x hip_y hip_z knee ankle_x ankle_y
  return jnp.concatenate(legs)


def advance(phase, dt, params, swing_flipped, new_swing):
  """The clock after `dt` s; snapped to the start of the new swing leg's half when the flag flipped.

  new_swing is the one-hot (right, left) swing flag after the step.
  """
  ticked = jnp.mod(phase + dt / params.period, 1.0)
  snapped = jnp.where(new_swing[0] > 0, 0.0, 0.5)
  return jnp.where(swing_flipped, snapped, ticked)


def plot(path, params=None):
  """Saves the reference joint trajectories over one stride (the issue's picture of the expert)."""
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  params = params or default_params()
  phases = np.linspace(0.0, 1.0, 200, endpoint=False)
  q = np.stack([np.asarray(joint_targets(jnp.asarray(p), params)) for p in phases])
  fig, axes = plt.subplots(1, 3, figsize=(11, 3.2), dpi=110, sharex=True)
  for ax, joint in zip(axes, ("hip_y", "knee", "ankle_y")):
    for side, style in (("right", "-"), ("left", "--")):
      j = robot.JOINTS.index(f"{side}_{joint}")
      ax.plot(phases * params.period, q[:, j], style, label=side)
    ax.set_title(joint)
    ax.set_xlabel("time in stride (s)")
    ax.grid(alpha=0.3)
  axes[0].set_ylabel("rad")
  axes[0].legend()
  fig.suptitle(f"expert walking motion: period {params.period} s, reference speed "
               f"{speed(params):.2f} m/s (right leg swings first)")
  fig.tight_layout()
  fig.savefig(path)
  plt.close(fig)


if __name__ == "__main__":
  # python -m mjx_setup.sim.reference [PNG] [MOTION]: the gait, or an artifact's keyframe motion.
  out = sys.argv[1] if len(sys.argv) > 1 else "docs/expert_motion.png"
  name = sys.argv[2] if len(sys.argv) > 2 else "walk"
  if name == "walk":
    plot(out)
  else:
    _motion(name).plot(out, motion_params(name), f"expert {name} motion")
