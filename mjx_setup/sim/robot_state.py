"""The paper's 51-value robot state, in its order, from MJX (or native MuJoCo) data.

  J (12)  joint positions, rad          | qpos of the leg joints, right leg then left
  Jv (12) joint velocities, rad/s       | qvel of the same joints
  c_t (8) foot contacts now             | one Boolean per sole sphere: right toe_r, toe_l, heel_r,
  c_t-1 (8) foot contacts one step ago  |   heel_l, then the left foot in the same order
  v (3)   base linear velocity, m/s     | in the heading (yaw) frame: x forward, y left, z up
  w (3)   base angular velocity, rad/s  | in the base frame (a gyro's reading)
  pitch, roll (2) base Euler angles     | ZYX (yaw-pitch-roll) convention
  h (1)   base height above the terrain | torso origin z minus the surface height under it
  s_right, s_left (2) swing-foot flags  | one-hot; flips when the swing foot touches down
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mjx_setup.sim import robot
from mjx_setup.sim import terrain as terrain_lib

STATE_SIZE = 51
NAMES = (tuple(f"J_{j}" for j in robot.JOINTS) + tuple(f"Jv_{j}" for j in robot.JOINTS)
         + tuple(f"c_{g}" for g in robot.CONTACT_GEOMS) + tuple(f"cprev_{g}" for g in robot.CONTACT_GEOMS)
         + ("vx", "vy", "vz", "wx", "wy", "wz", "pitch", "roll", "height", "s_right", "s_left"))
assert len(NAMES) == STATE_SIZE
SLICES = dict(joint_pos=slice(0, 12), joint_vel=slice(12, 24), contacts=slice(24, 32),
              prev_contacts=slice(32, 40), lin_vel=slice(40, 43), ang_vel=slice(43, 46),
              pitch=46, roll=47, height=48, swing=slice(49, 51))


def quat_to_euler(q):
  """(roll, pitch, yaw) of a wxyz quaternion, ZYX convention."""
  w, x, y, z = q[0], q[1], q[2], q[3]
  roll = jnp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
  pitch = jnp.arcsin(jnp.clip(2 * (w * y - z * x), -1.0, 1.0))
  yaw = jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
  return roll, pitch, yaw


def yaw_of(quat):
  """Heading (rad) of MuJoCo quaternions (..., 4), (w, x, y, z): quat_to_euler's yaw, batched."""
  return quat_to_euler(jnp.moveaxis(jnp.asarray(quat), -1, 0))[2]


def contact_flags(contact_geom, contact_dist, sphere_ids: np.ndarray):
  """(8,) float flags: sphere i touches the terrain (some contact of it with distance <= 0).

  Works on MJX's fixed-size contact arrays and, given as NumPy, on MuJoCo C's `data.contact`.
  """
  xp = jnp if isinstance(contact_dist, jax.Array) else np
  touching = contact_dist <= 0.0
  is_sphere = (contact_geom[:, 0, None] == sphere_ids) | (contact_geom[:, 1, None] == sphere_ids)
  return xp.any(is_sphere & touching[:, None], axis=0).astype(xp.float32)


def both_feet_down(contacts):
  """() bool: each foot has some sole sphere in contact (contacts: (8,), right foot then left)."""
  return jnp.all(contacts.reshape(2, 4).max(axis=1) > 0)


def update_swing(swing, contacts, prev_contacts):
  """Flip the one-hot swing flags when the swing foot touches down (no contact before, some now)."""
  feet_now = contacts.reshape(2, 4).max(axis=1)
  feet_before = prev_contacts.reshape(2, 4).max(axis=1)
  touchdown = (feet_now > 0) & (feet_before == 0)
  swing_touchdown = jnp.sum(swing * touchdown) > 0
  return jnp.where(swing_touchdown, swing[::-1], swing)


def build(qpos, qvel, contacts, prev_contacts, swing, heights, grid: terrain_lib.GridSpec,
          idx: robot.Indices):
  """The 51-vector from raw quantities (shared by the MJX env and native MuJoCo replays)."""
  pos, quat = qpos[0:3], qpos[3:7]
  roll, pitch, yaw = quat_to_euler(quat)
  c, s = jnp.cos(yaw), jnp.sin(yaw)
  vx, vy, vz = qvel[0], qvel[1], qvel[2]          # free joint: world-frame linear velocity
  lin_vel = jnp.stack([c * vx + s * vy, -s * vx + c * vy, vz])
  ang_vel = qvel[3:6]                               # free joint: body-frame angular velocity
  height = pos[2] - terrain_lib.height_at(heights, grid, pos[0], pos[1])
  return jnp.concatenate([
      qpos[idx.qpos_joints], qvel[idx.qvel_joints], contacts, prev_contacts, lin_vel, ang_vel,
      jnp.stack([pitch, roll, height]), swing]).astype(jnp.float32)
