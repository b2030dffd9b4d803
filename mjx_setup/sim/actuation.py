"""How a policy's action becomes motor torques: the paper's direct torques, or a PD residual.

"torque" (the paper): the action in [-1, 1] is the normalised motor torque (torque / gear).

"pd_residual": the action is a joint-angle offset from the expert motion (reference.py),
  target = reference(phase) + residual_scale * action, and the robot's own motors track it with a
  PD loop at the physics rate, within the same torque limits (|torque| <= gear):
  torque / gear = clip(kp * (target - q) - kd * qdot, -1, 1).
  The policy still acts only through the 12 joint motors (no external forces); what changes is
  that an action of zero already swings the legs in the expert rhythm, so PPO only has to learn
  the balance corrections around it. On this 2-core CPU the paper's torque-level policy did not
  learn to walk unassisted in 7M env steps (docs/history.md, "Walk"), which is why the walk
  policy uses this mode.

Both the MJX env and the native MuJoCo C replay call `motor_command` every physics step.

A heading hold (`heading_hold`, off by default; not in the paper) can steer the walk policy's
hip-yaw targets back toward the course heading, by default only after a target policy has handed
back to it, or (roles "gait") those of every policy on the walking gait, throughout. The paper's
robot state has no heading, so a walk policy cannot see that it has turned (docs/training.md,
"Heading hold": from the states a landing leaves, it drifts off course in ~20% of runs).
"""
from __future__ import annotations

import jax.numpy as jnp
import ml_collections
import numpy as np

from mjx_setup.sim import robot

MODES = ("torque", "pd_residual")


def default_params() -> ml_collections.ConfigDict:
  return ml_collections.ConfigDict(dict(
      mode="torque",
      kp=2.0,               # fraction of the motor's gear per rad of tracking error
      kd=0.02,              # fraction of gear per rad/s (stable at 120 Hz on the 1 kg feet)
      residual_scale=0.3,   # rad of offset from the expert motion at |action| = 1
  ))


HIP_YAW = tuple(robot.JOINTS.index(f"{side}_hip_z") for side in robot.SIDES)   # (right, left)


def default_heading_hold() -> ml_collections.ConfigDict:
  return ml_collections.ConfigDict(dict(
      stance=0.0,   # rad of the stance leg's hip-yaw target per rad of heading: turns the pelvis back
      swing=0.0,    # rad of the swing leg's per rad of heading, opposite: points the next foot back
      # rad of heading per m of side offset (through atan) that the hold aims back toward the
      # course's centre line, y = 0: 0 holds the heading alone (a walker that drifted sideways
      # walks on parallel to the course); > 0 also steers it back to the middle
      lateral=0.0,
      # Only once a target policy has handed back (state.info["returned"]): the walk-in before the
      # switch stays the walk the setup policy was trained with. False: whenever the walk acts.
      from_handback=True,
      # "walk": the walk role alone (as from_handback says); "gait": whichever role acts while the
      # walking gait drives (walk, setup and walking-target policies), never a keyframed motion.
      roles="walk",
  ))


HOLD_ROLES = ("walk", "gait")


def heading_hold(gains, from_handback: bool = True, roles: str = "walk") -> ml_collections.ConfigDict:
  """A heading hold of (stance, swing[, lateral]) gains. from_handback False: whenever the walk role acts,
  which in a policy's own env (no roles in its info) is throughout, whatever policy acts. roles
  "gait": whenever the walking gait drives, whatever role acts (from_handback does not apply)."""
  hold = default_heading_hold()
  gains = [float(g) for g in gains]
  if len(gains) not in (2, 3):
    raise ValueError(f"heading_hold must be (stance, swing[, lateral]) gains, got {tuple(gains)}")
  hold.stance, hold.swing = gains[:2]
  hold.lateral = gains[2] if len(gains) == 3 else 0.0
  hold.from_handback = from_handback
  hold.roles = roles
  return hold


def hold_words(gains) -> str:
  """A heading hold's (stance, swing[, lateral]) gains as words for results' titles."""
  lateral = f", lateral {gains[2]:g} rad/m" if len(gains) > 2 and gains[2] else ""
  return f"{gains[0]:g} / {gains[1]:g}{lateral}"


def heading_hold_of(env_config) -> ml_collections.ConfigDict:
  """An env config's heading hold (configs saved before it existed have none: off)."""
  return env_config.get("heading_hold") or default_heading_hold()


def heading_hold_on(hold) -> bool:
  return bool(hold.stance or hold.swing)


def check(params) -> None:
  if params.mode not in MODES:
    raise ValueError(f"unknown actuation mode {params.mode!r}; expected one of {list(MODES)}")


def check_heading_hold(hold, params) -> None:
  for key in ("stance", "swing"):
    if not hold[key] >= 0.0:
      raise ValueError(f"heading_hold.{key} must be >= 0 (rad per rad), got {hold[key]}")
  if not hold.get("lateral", 0.0) >= 0.0:
    raise ValueError(f"heading_hold.lateral must be >= 0 (rad per m), got {hold.lateral}")
  if hold.get("roles", "walk") not in HOLD_ROLES:
    raise ValueError(f"heading_hold.roles must be one of {list(HOLD_ROLES)}, got {hold.roles!r}")
  if heading_hold_on(hold) and params.mode != "pd_residual":
    raise ValueError(f"a heading hold moves the PD targets; actuation mode {params.mode!r} has none")


def hold_gains(hold) -> tuple:
  """A heading hold config's (stance, swing, lateral) gains, zeros when it is off: what a target
  trained under a hold keeps in a switching system (env `target_holds`, controller.RoleTable)."""
  return ((float(hold.stance), float(hold.swing), float(hold.get("lateral", 0.0)))
          if heading_hold_on(hold) else (0.0, 0.0, 0.0))


def heading_held(ref_joints, yaw, swing, hold, y=0.0):
  """`ref_joints` with the hip-yaw targets moved by the heading hold: at heading `yaw` (rad, 0
  along the course) and side offset `y` (m), with e = yaw + atan(hold.lateral * y) the heading's
  error from one aimed back at the centre line, the stance leg's by +hold.stance * e and the swing
  leg's (swing: (2,) one-hot, right then left) by -hold.swing * e. `hold` is a heading hold config
  or its (3,) gains (stance, swing, lateral) as an array. Works on jax and NumPy arrays alike."""
  xp = np if isinstance(ref_joints, np.ndarray) else jnp
  if hasattr(hold, "get"):
    stance, swing_gain, lateral = hold.stance, hold.swing, hold.get("lateral", 0.0)
  else:
    stance, swing_gain, lateral = hold[0], hold[1], hold[2]
  # (a config's lateral 0: the env's step program stays the heading-only one)
  error = yaw + xp.arctan(lateral * y) if not isinstance(lateral, float) or lateral else yaw
  offset = xp.where(swing > 0.5, -swing_gain * error, stance * error)
  hip = xp.asarray(HIP_YAW)
  if xp is np:
    out = ref_joints.copy()
    out[hip] += offset
    return out
  return ref_joints.at[hip].add(offset)


def steered(ref_joints, yaw, swing, y, hold, steering, own_gains=None):
  """The PD targets under the heading holds, for the env and the native C replay alike:
  `ref_joints` moved by the config's `hold` where `steering` (the env's rule: which role, after
  which hand-back), and by the acting target's own trained hold where its `own_gains` (3,) are not
  all zero (a system env's state.info["target_hold"]; None: no such key). The target's own hold
  wins where both would steer."""
  xp = np if isinstance(ref_joints, np.ndarray) else jnp
  out = ref_joints
  if heading_hold_on(hold):
    out = xp.where(steering, heading_held(ref_joints, yaw, swing, hold, y), out)
  if own_gains is not None:
    out = xp.where(xp.any(own_gains > 0.0), heading_held(ref_joints, yaw, swing, own_gains, y), out)
  return out


def motor_command(action, ref_joints, q, qdot, params):
  """(12,) normalised torques in [-1, 1] (ctrl) for an action at the current joint state.

  Works on jax and NumPy arrays alike (the env and the native C replay share it).
  """
  xp = np if isinstance(action, np.ndarray) else jnp
  if params.mode == "torque":
    return xp.clip(action, -1.0, 1.0)
  target = ref_joints + params.residual_scale * xp.clip(action, -1.0, 1.0)
  return xp.clip(params.kp * (target - q) - params.kd * qdot, -1.0, 1.0)


def gait_scale(a):
  """The gait scale g = 1 + min(a, 0) of the gait action a in [-1, 1] (a >= 0: the full gait)."""
  return 1.0 + jnp.minimum(a, 0.0)


def gait_scaled(action, ref_joints, stance, walking, scale_residual: bool):
  """(residual, reference joints) under the gait action action[-1]: its gait_scale g scales the
  walk gait's swing about `stance` (and the residual action[:-1] if `scale_residual`) while
  `walking` (the default or setup policy acts; the target's motion is its own)."""
  residual, gait = action[:-1], gait_scale(action[-1])
  ref_joints = jnp.where(walking, stance + gait * (ref_joints - stance), ref_joints)
  if scale_residual:
    residual = jnp.where(walking, gait * residual, residual)
  return residual, ref_joints
