"""MJX against native MuJoCo C (mujoco.mj_step) on the project's model: a passive fall and a stand.

Tolerances: the two engines share the model and solver settings, but MJX's heightfield collision
keeps at most 4 contacts per sphere-hfield pair and runs in float32, so contact-rich trajectories
drift apart slowly; over the horizons below the state agrees to the stated tolerances.
"""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_setup import robot
from mjx_setup import terrain as T

G = T.SINGLE_GRID
STEPS = 90                       # 0.75 s at 120 Hz
FALL_TOL, STAND_TOL = 1e-2, 3e-3  # max |qpos difference| (m or rad) over the horizon


@pytest.fixture(scope="module")
def setup():
  model = robot.load_model(G)
  ter = T.make_single(jax.random.PRNGKey(0), T.JUMP, 1.0)
  robot.set_heights(model, np.asarray(ter.heights), G)
  return model, mjx.put_model(model), robot.indices(model), jax.jit(mjx.step)


def _pd(idx, qpos, qvel):
  """A joint PD holding the straight standing pose (same law on both sides)."""
  return np.clip(-1.0 * qpos[idx.qpos_joints] - 0.05 * qvel[idx.qvel_joints], -1.0, 1.0)


def _compare(setup, hold_pose: bool, x0: float, ground: float = 0.0):
  model, mx, idx, step = setup
  data = mujoco.MjData(model)
  data.qpos[0], data.qpos[2] = x0, ground + robot.STAND_HEIGHT + 0.03   # dropped from 3 cm
  data.qvel[0] = 0.3 if ground == 0.0 else 0.0
  mujoco.mj_forward(model, data)
  dx = mjx.put_data(model, data)
  errors, heights = [], []
  for _ in range(STEPS):
    if hold_pose:
      data.ctrl[:] = _pd(idx, data.qpos, data.qvel)
      dx = dx.replace(ctrl=jnp.asarray(_pd(idx, np.asarray(dx.qpos), np.asarray(dx.qvel)), jnp.float32))
    mujoco.mj_step(model, data)
    dx = step(mx, dx)
    errors.append(np.abs(np.asarray(dx.qpos) - data.qpos).max())
    heights.append(data.qpos[2])
  return np.array(errors), np.array(heights), data


def test_passive_fall_matches_mj_step(setup):
  errors, heights, data = _compare(setup, hold_pose=False, x0=1.0)
  assert heights[-1] < robot.STAND_HEIGHT - 0.3   # it really falls (knees buckle)
  assert errors.max() < FALL_TOL, errors.max()


def test_stand_matches_mj_step(setup):
  errors, heights, data = _compare(setup, hold_pose=True, x0=1.0)
  assert abs(heights[-1] - robot.STAND_HEIGHT) < 0.05   # it stands on its sole spheres
  assert data.ncon > 0
  assert errors.max() < STAND_TOL, errors.max()


def test_stand_on_the_block_matches_mj_step(setup):
  errors, heights, _ = _compare(setup, hold_pose=True, x0=T.ARTIFACT_X0 + 0.08, ground=0.5)
  assert heights[-1] > 0.5 + robot.STAND_HEIGHT - 0.05   # standing on the 0.5 m block
  assert errors.max() < STAND_TOL, errors.max()
