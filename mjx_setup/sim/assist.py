"""Guided assistance (stages 1-2 of the guided curriculum, Tidd 2020): forces toward the expert motion.

While a policy is young, PD forces pull its joints toward the expert motion and hold the base on
the expert's height and forward speed and level, so episodes last long enough to learn from. Each
env carries its own assistance level in [0, 1] (`state.info["assist"]`) that scales every force;
the guided curriculum (training/curriculum.py, stage 2) lowers it after a successful episode and raises it
after a failure, so the forces fade to zero as the policy succeeds without them. All inside jit.

The forces go into MJX's `qfrc_applied` (generalised forces): the free joint's first three entries
are a world-frame force on the base, the next three a torque in the base frame, then one torque per
leg joint.
"""
from __future__ import annotations

import jax.numpy as jnp
import ml_collections

from mjx_setup.sim import robot_state


def default_params() -> ml_collections.ConfigDict:
  return ml_collections.ConfigDict(dict(
      level=0.0,           # starting level per env; 0 = no assistance
      joint_kp=1.0,        # joint stiffness as a fraction of the motor's gear per rad of error
      joint_kd=0.01,       # joint damping, fraction of gear per rad/s (stable on the 1 kg feet)
      height_kp=2000.0,    # N/m toward the expert's base height (2x the weight at 0.2 m sag)
      height_kd=200.0,     # N s/m on vertical speed
      speed_kp=150.0,      # N per m/s of forward speed below/above the expert's, along the heading
      tilt_kp=600.0,       # N m/rad toward zero pitch and roll
      tilt_kd=60.0,        # N m s/rad on pitch and roll rates
      yaw_kd=30.0,         # N m s/rad on yaw rate (the state has no yaw: hold the heading)
      success_step=0.1,    # level decrease after a successful episode (10 to go from 1 to 0)
      failure_step=0.05,   # level increase after a fall or a timeout (settles near 1/3 success)
  ))


def forces(qpos, qvel, height, ref_joints, ref_speed, ref_height, gear, idx, params):
  """(nv,) qfrc_applied at full assistance (level 1) from MJX qpos/qvel and the base height.

  Evaluated every physics step: a PD force held over the control period would need much lower
  gains to stay stable on the light feet.
  """
  roll, pitch, yaw = robot_state.quat_to_euler(qpos[3:7])
  heading = jnp.stack([jnp.cos(yaw), jnp.sin(yaw)])
  w = qvel[3:6]                                   # base-frame angular velocity
  push = params.speed_kp * (ref_speed - heading @ qvel[0:2])
  lift = params.height_kp * (ref_height - height) - params.height_kd * qvel[2]
  torque = jnp.stack([-params.tilt_kp * roll - params.tilt_kd * w[0],
                      -params.tilt_kp * pitch - params.tilt_kd * w[1],
                      -params.yaw_kd * w[2]])
  joints = gear * (params.joint_kp * (ref_joints - qpos[idx.qpos_joints])
                   - params.joint_kd * qvel[idx.qvel_joints])
  qfrc = jnp.zeros_like(qvel)
  qfrc = qfrc.at[0:3].set(jnp.concatenate([push * heading, lift[None]]))
  qfrc = qfrc.at[3:6].set(torque)
  return qfrc.at[idx.qvel_joints].set(joints)
