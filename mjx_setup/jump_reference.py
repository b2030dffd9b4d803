"""The expert jump motion: a hand-designed two-footed jump over the block (joint angles and base motion).

The jump target policy follows it the way the walk policy follows the walking gait (reference.py;
same interface: `joint_targets`, `advance`, `base_targets`). Unlike the gait it is not periodic: the
phase p in [0, 1] is time since the target policy took over divided by `duration`, and it stays at 1
(standing) once the jump is done. Both legs move together (hip_x, hip_z, ankle_x stay 0; the ankle
keeps the sole parallel to the ground), through keyframes that are interpolated linearly:

  stand -> crouch (load the legs) -> push-off (extend) -> tuck (feet up under the body, over the
  block) -> reach (legs out for touchdown) -> absorb -> stand.

The base keyframes (height of the torso frame above the start ground, forward speed) are the
trajectory the assistance pulls along and the jump reward tracks: a ballistic flight of ~0.35 s at
~1.8 m/s forward carries the tucked feet (~0.65 m above the ground at the apex) over the 0.5 m x
0.3 m block from a standing start 0.5-0.7 m before it (the target policy's start distribution, env config
`start_x` in the target run config).
"""
from __future__ import annotations

import jax.numpy as jnp
import ml_collections
import numpy as np

from mjx_setup import robot

# Keyframes, seconds from the start of the jump. Joint angles in rad (hip_y < 0: thigh forward).
HEIGHT_ABOVE_TERRAIN = False   # base_targets' height is above the start ground (not the block top)
KEY_TIMES = (0.0, 0.3, 0.45, 0.6, 0.8, 1.0, 1.25, 1.6)
KEY_HIP = (0.0, -0.6, 0.1, -1.4, -1.4, -0.5, -0.4, 0.0)
KEY_KNEE = (0.15, 1.2, 0.05, 2.1, 2.1, 0.7, 0.8, 0.15)
KEY_BASE_HEIGHT = (0.98, 0.78, 1.02, 1.3, 1.3, 1.05, 0.85, 0.98)
KEY_BASE_SPEED = (0.0, 0.5, 1.8, 1.8, 1.8, 1.5, 0.5, 0.0)
KEY_ANKLE = (0.0,) * len(KEY_TIMES)   # ankle_y beyond keeping the sole parallel (< 0: toes down)


def default_params() -> ml_collections.ConfigDict:
  return ml_collections.ConfigDict(dict(
      motion="jump",
      duration=KEY_TIMES[-1],   # s from the take-over to standing again
      time_scale=1.0,           # >1 slows every keyframe down (a gentler jump)
  ))


def _keyframe_time(phase, params):
  # The phase runs over duration * time_scale s of real time (advance) and over the keyframes'
  # duration s of keyframe time.
  return jnp.clip(phase, 0.0, 1.0) * params.duration


def _interp(phase, values, params):
  return jnp.interp(_keyframe_time(phase, params), jnp.asarray(KEY_TIMES), jnp.asarray(values))


def joints_at(t, times, hip, knee, ankle):
  """(12,) joint angles at keyframe time `t` (s) through keyframe arrays (jump_design.py varies
  them), in robot.JOINTS order; the ankle keeps the sole parallel to the torso plus `ankle`."""
  hip, knee, ankle = (jnp.interp(t, times, v) for v in (hip, knee, ankle))
  zero = jnp.zeros_like(hip)
  leg = jnp.stack([zero, hip, zero, knee, zero, ankle - (hip + knee)])   # hip_x hip_y hip_z knee ankle_x ankle_y
  return jnp.concatenate([leg, leg])


def joint_targets(phase, params):
  """(12,) reference joint angles at jump phase `phase` in [0, 1], in robot.JOINTS order."""
  return joints_at(_keyframe_time(phase, params),
                   *(jnp.asarray(k) for k in (KEY_TIMES, KEY_HIP, KEY_KNEE, KEY_ANKLE)))


def advance(phase, dt, params, swing_flipped=None, new_swing=None):
  """The phase after `dt` s; it stops at 1 (the swing flags do not drive the jump clock)."""
  del swing_flipped, new_swing
  return jnp.minimum(phase + dt / (params.duration * params.time_scale), 1.0)


def base_targets(phase, params):
  """(height of the torso frame above the start ground (m), forward speed (m/s)) at `phase`."""
  return _interp(phase, KEY_BASE_HEIGHT, params), _interp(phase, KEY_BASE_SPEED, params)


def plot(path, params=None):
  """Saves the jump's joint and base keyframe trajectories (the picture of the expert jump)."""
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  params = params or default_params()
  phases = np.linspace(0.0, 1.0, 200)
  t = phases * params.duration * params.time_scale
  q = np.stack([np.asarray(joint_targets(jnp.asarray(p), params)) for p in phases])
  height, speed = (np.asarray(v) for v in base_targets(jnp.asarray(phases), params))
  fig, axes = plt.subplots(1, 3, figsize=(11, 3.2), dpi=110, sharex=True)
  for joint in ("hip_y", "knee", "ankle_y"):
    axes[0].plot(t, q[:, robot.JOINTS.index(f"right_{joint}")], label=joint)
  axes[0].set_title("joints (both legs)")
  axes[0].set_ylabel("rad")
  axes[0].legend()
  axes[1].plot(t, height)
  axes[1].set_title("base height above start ground (m)")
  axes[2].plot(t, speed)
  axes[2].set_title("base forward speed (m/s)")
  for ax in axes:
    ax.set_xlabel("time since take-over (s)")
    ax.grid(alpha=0.3)
  fig.suptitle("expert jump motion over the 0.5 m block")
  fig.tight_layout()
  fig.savefig(path)
  plt.close(fig)


if __name__ == "__main__":
  import sys
  plot(sys.argv[1] if len(sys.argv) > 1 else "docs/expert_jump.png")
