"""MJX against native MuJoCo C (mujoco.mj_step) on the project's model: a passive fall and a stand.

Where the two engines solve the same problem they agree to float32 rounding: the passive fall on a
plane with a converged solver ends 0.02 mm apart (0.00 mm with jax_enable_x64). On the project's
settings two things make them differ, measured on mujoco 4.2.0 + mujoco-mjx 4.2.0 (docs/history.md,
"Physics"): the Newton solver stopped at 3 iterations (3 line-search steps) returns different
accelerations in the two implementations once the toes start to chatter (one step from the same
state: 0.57 m/s apart on a plane), and on a heightfield C makes one contact per foot sphere where
MJX makes up to 4 (one per nearby triangle). So the fall is compared tightly until the toes first
leave the ground, and loosely over the whole fall.
"""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_setup.sim import robot
from mjx_setup.sim import terrain as T

G = T.SINGLE_GRID
STEPS = 90                       # 0.75 s at 120 Hz
TOES_LEAVE = 50                  # the fall's steps before its toes first chatter (C: 8 -> 4 contacts)
# max |qpos difference| (m or rad): until the toes leave (measured 0.95 mm), over the whole fall
# (25.5 mm; the drop is ~0.7 m), converged on a plane (0.02 mm), standing (well under 1 mm)
FALL_EARLY_TOL, FALL_TOL, EXACT_TOL, STAND_TOL = 2e-3, 4e-2, 1e-4, 3e-3


@pytest.fixture(scope="module")
def setup():
  model = robot.load_model(G)
  ter = T.make_single(jax.random.PRNGKey(0), T.terrain_code("jump"), 1.0)
  robot.set_heights(model, np.asarray(ter.heights), G)
  return model, mjx.put_model(model), robot.indices(model), jax.jit(mjx.step)


def _pd(idx, qpos, qvel):
  """A joint PD holding the straight standing pose (same law on both sides)."""
  return np.clip(-1.0 * qpos[idx.qpos_joints] - 0.05 * qvel[idx.qvel_joints], -1.0, 1.0)


@pytest.fixture(scope="module")
def plane_converged():
  """The biped over a plane instead of the heightfield, its solver run to convergence."""
  spec = mujoco.MjSpec.from_file(str(robot.BIPED_XML))
  floor = spec.geom("terrain")
  floor.type, floor.hfieldname, floor.size, floor.pos = mujoco.mjtGeom.mjGEOM_PLANE, "", [20, 20, 0.1], [0, 0, 0]
  model = spec.compile()
  model.opt.iterations, model.opt.ls_iterations = 50, 30
  return model, mjx.put_model(model), robot.indices(model), jax.jit(mjx.step)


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
  assert errors[:TOES_LEAVE].max() < FALL_EARLY_TOL, errors[:TOES_LEAVE].max()
  assert errors.max() < FALL_TOL, errors.max()


def test_passive_fall_on_a_plane_with_a_converged_solver_matches_mj_step_exactly(plane_converged):
  errors, heights, _ = _compare(plane_converged, hold_pose=False, x0=1.0)
  assert heights[-1] < robot.STAND_HEIGHT - 0.3
  assert errors.max() < EXACT_TOL, errors.max()


def test_stand_matches_mj_step(setup):
  errors, heights, data = _compare(setup, hold_pose=True, x0=1.0)
  assert abs(heights[-1] - robot.STAND_HEIGHT) < 0.05   # it stands on its sole spheres
  assert data.ncon > 0
  assert errors.max() < STAND_TOL, errors.max()


def test_stand_on_the_block_matches_mj_step(setup):
  errors, heights, _ = _compare(setup, hold_pose=True, x0=T.ARTIFACT_X0 + 0.08, ground=0.5)
  assert heights[-1] > 0.5 + robot.STAND_HEIGHT - 0.05   # standing on the 0.5 m block
  assert errors.max() < STAND_TOL, errors.max()
