"""How a policy's action becomes motor torques: the paper's direct torques, or a PD residual.

"torque" (the paper): the action in [-1, 1] is the normalised motor torque (torque / gear).

"pd_residual": the action is a joint-angle offset from the expert motion (reference.py),
  target = reference(phase) + residual_scale * action, and the robot's own motors track it with a
  PD loop at the physics rate, within the same torque limits (|torque| <= gear):
  torque / gear = clip(kp * (target - q) - kd * qdot, -1, 1).
  The policy still acts only through the 12 joint motors (no external forces); what changes is
  that an action of zero already swings the legs in the expert rhythm, so PPO only has to learn
  the balance corrections around it. On this 2-core CPU the paper's torque-level policy did not
  learn to walk unassisted in 7M env steps (see README, "Walking policy"), which is why the walk
  policy uses this mode.

Both the MJX env and the native MuJoCo C replay call `motor_command` every physics step.
"""
from __future__ import annotations

import jax.numpy as jnp
import ml_collections
import numpy as np

MODES = ("torque", "pd_residual")


def default_params() -> ml_collections.ConfigDict:
  return ml_collections.ConfigDict(dict(
      mode="torque",
      kp=2.0,               # fraction of the motor's gear per rad of tracking error
      kd=0.02,              # fraction of gear per rad/s (stable at 120 Hz on the 1 kg feet)
      residual_scale=0.3,   # rad of offset from the expert motion at |action| = 1
  ))


def check(params) -> None:
  if params.mode not in MODES:
    raise ValueError(f"unknown actuation mode {params.mode!r}; expected one of {list(MODES)}")


def motor_command(action, ref_joints, q, qdot, params):
  """(12,) normalised torques in [-1, 1] (ctrl) for an action at the current joint state.

  Works on jax and NumPy arrays alike (the env and the native C replay share it).
  """
  xp = np if isinstance(action, np.ndarray) else jnp
  if params.mode == "torque":
    return xp.clip(action, -1.0, 1.0)
  target = ref_joints + params.residual_scale * xp.clip(action, -1.0, 1.0)
  return xp.clip(params.kp * (target - q) - params.kd * qdot, -1.0, 1.0)
