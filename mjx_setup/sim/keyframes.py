"""An expert motion through keyframes (an artifact's `motion`, artifacts/base.py Keyframes): the
joint angles and base motion a target policy follows, as the walk follows its gait (reference.py;
same interface: `joint_targets`, `advance`, `base_targets`, `HEIGHT_ABOVE_TERRAIN`).

Unlike the gait it is not periodic: the phase p in [0, 1] is time since the target policy took over
divided by `duration * time_scale`, and it stays at 1 once the motion is done. Both legs move
together through keyframes interpolated linearly. The base keyframes (height of the torso frame
above the start ground, forward speed) are the trajectory the assistance pulls along and the
target's reward tracks.
"""
from __future__ import annotations

import jax.numpy as jnp
import ml_collections
import numpy as np

from mjx_setup.artifacts.base import Keyframes


def default_params(name: str, keyframes: Keyframes) -> ml_collections.ConfigDict:
  """The env config's `reference` for the motion of artifact `name`."""
  return ml_collections.ConfigDict(dict(
      motion=name,
      duration=keyframes.times[-1],   # s from the take-over to standing again
      time_scale=1.0,                 # >1 slows every keyframe down (a gentler motion)
  ))


def joints_at(t, times, hip, knee, ankle):
  """(12,) joint angles at keyframe time `t` (s) through keyframe arrays (scripts/keyframe_search.py
  varies them), in robot.JOINTS order; the ankle keeps the sole parallel to the torso plus `ankle`."""
  hip, knee, ankle = (jnp.interp(t, times, v) for v in (hip, knee, ankle))
  zero = jnp.zeros_like(hip)
  leg = jnp.stack([zero, hip, zero, knee, zero, ankle - (hip + knee)])   # hip_x hip_y hip_z knee ankle_x ankle_y
  return jnp.concatenate([leg, leg])


class KeyframeMotion:
  """The motion of one artifact's keyframes; see the module docstring."""

  HEIGHT_ABOVE_TERRAIN = False   # base_targets' height is above the start ground (not the artifact)

  def __init__(self, keyframes: Keyframes):
    self.keyframes = keyframes

  def _keyframe_time(self, phase, params):
    # The phase runs over duration * time_scale s of real time (advance) and over the keyframes'
    # duration s of keyframe time.
    return jnp.clip(phase, 0.0, 1.0) * params.duration

  def _interp(self, phase, values, params):
    return jnp.interp(self._keyframe_time(phase, params), jnp.asarray(self.keyframes.times),
                      jnp.asarray(values))

  def joint_targets(self, phase, params):
    """(12,) reference joint angles at phase `phase` in [0, 1], in robot.JOINTS order."""
    k = self.keyframes
    return joints_at(self._keyframe_time(phase, params),
                     *(jnp.asarray(v) for v in (k.times, k.hip, k.knee, k.ankle)))

  def advance(self, phase, dt, params, swing_flipped=None, new_swing=None):
    """The phase after `dt` s; it stops at 1 (the swing flags do not drive this clock)."""
    del swing_flipped, new_swing
    return jnp.minimum(phase + dt / (params.duration * params.time_scale), 1.0)

  def base_targets(self, phase, params):
    """(height of the torso frame above the start ground (m), forward speed (m/s)) at `phase`."""
    return (self._interp(phase, self.keyframes.base_height, params),
            self._interp(phase, self.keyframes.base_speed, params))

  def plot(self, path, params, title: str):
    """Saves the joint and base keyframe trajectories (the picture of the expert motion)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mjx_setup.sim import robot
    phases = np.linspace(0.0, 1.0, 200)
    t = phases * params.duration * params.time_scale
    q = np.stack([np.asarray(self.joint_targets(jnp.asarray(p), params)) for p in phases])
    height, speed = (np.asarray(v) for v in self.base_targets(jnp.asarray(phases), params))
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
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
