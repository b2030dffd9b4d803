"""The MJX env: observation layout, the 51-d robot state, start distribution, depth timing, errors."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_setup.policies import controller
from mjx_setup.sim import actuation
from mjx_setup.sim import depth as depth_lib
from mjx_setup.sim import env as E
from mjx_setup.sim import env_config as env_config_lib
from mjx_setup.sim import reference
from mjx_setup.sim import robot
from mjx_setup.sim import robot_state as RS
from mjx_setup.sim import start_states as SS
from mjx_setup.sim import terrain as T
from mjx_setup.training import ppo as training_ppo

S = RS.SLICES
N_ENVS = 16


@pytest.fixture(scope="module")
def env():
  return E.make(terrain="jump", difficulty=1.0)


@pytest.fixture(scope="module")
def fns(env):
  return dict(reset=jax.jit(env.reset), step=jax.jit(env.step),
              vreset=jax.jit(jax.vmap(env.reset)))


def _hold(env, state):
  """Joint PD toward the straight standing pose, as normalised torques."""
  idx = env.idx
  q = state.pipeline_state.data.qpos[idx.qpos_joints]
  qd = state.pipeline_state.data.qvel[idx.qvel_joints]
  return jnp.clip(-1.0 * q - 0.05 * qd, -1.0, 1.0)


def test_observation_layout(env, fns):
  state = fns["reset"](jax.random.PRNGKey(0))
  assert state.obs["state"].shape == (51,) and len(RS.NAMES) == 51
  assert state.obs["pixels/depth"].shape == (48, 48, 1)
  assert env.observation_size == {"state": (51,), "pixels/depth": (48, 48, 1)}
  assert env.action_size == 12
  depth = np.asarray(state.obs["pixels/depth"])
  assert 0.0 <= depth.min() and depth.max() <= 1.0 and depth.std() > 0.01
  vec = np.asarray(state.obs["state"])
  assert vec[S["height"]] == pytest.approx(robot.STAND_HEIGHT, abs=0.01)
  assert list(vec[S["swing"]]) == [1.0, 0.0]


def test_start_distribution(fns):
  states = fns["vreset"](jax.random.split(jax.random.PRNGKey(1), N_ENVS))
  data = states.pipeline_state.data
  before = np.asarray(states.pipeline_state.terrain.artifact_start[:, 0] - data.qpos[:, 0])
  y = np.asarray(data.qpos[:, 1])
  yaw = np.asarray(jax.vmap(lambda q: RS.quat_to_euler(q)[2])(data.qpos[:, 3:7]))
  assert before.min() >= 0.0 and before.max() <= 2.2 and before.std() > 0.3
  assert np.abs(y).max() <= 0.6 and y.std() > 0.15
  assert np.abs(yaw).max() <= 0.3 + 1e-6 and yaw.std() > 0.08


def test_start_distance_from_the_feet_keeps_every_start_on_the_floor_before_the_block(fns):
  """Measured from the base (the default), the nearest starts put the toes over the block and the
  reset stands the robot on its top; measured from the feet, every foot point is on the floor,
  the gap from the foremost one to the foot of the block's face is the sampled distance, and y and
  yaw are the same draws."""
  keys = jax.random.split(jax.random.PRNGKey(8), 64)
  base = fns["vreset"](keys).pipeline_state
  feet_env = E.make(terrain="jump", difficulty=1.0, depth="off", start_x_from="feet")
  feet = jax.jit(jax.vmap(feet_env.reset))(keys).pipeline_state
  base_before = np.asarray(base.terrain.artifact_start[:, 0] - base.data.qpos[:, 0])
  z = {name: np.asarray(s.data.qpos[:, 2]) - robot.STAND_HEIGHT for name, s in
       (("base", base), ("feet", feet))}
  assert (z["base"][base_before < 0.15] > 0.4).all() and (base_before < 0.15).sum() >= 2
  np.testing.assert_allclose(z["feet"], 0.002, atol=1e-6)
  yaw = np.asarray(RS.yaw_of(feet.data.qpos[:, 3:7]))
  fx, fy = E.FOOTPRINT
  foremost = feet.data.qpos[:, :1] + (np.cos(yaw)[:, None, None] * fx
                                      - np.sin(yaw)[:, None, None] * fy).reshape(64, -1)
  gap = np.asarray(feet.terrain.artifact_start[:, :1] - feet_env.grid.cell - foremost.max(axis=1,
                                                                                   keepdims=True))
  np.testing.assert_allclose(gap[:, 0], base_before, atol=1e-5)
  np.testing.assert_array_equal(np.asarray(feet.data.qpos[:, 1:2]), np.asarray(base.data.qpos[:, 1:2]))
  np.testing.assert_allclose(yaw, np.asarray(RS.yaw_of(base.data.qpos[:, 3:7])), atol=1e-6)


def test_start_noise_perturbs_the_stance_and_not_the_start_position(fns):
  noisy = E.make(terrain="jump", difficulty=1.0, depth="off", start_joint_noise=0.1,
                 start_velocity_noise=0.2)
  keys = jax.random.split(jax.random.PRNGKey(1), 4)
  plain = fns["vreset"](keys).pipeline_state.data
  moved = jax.jit(jax.vmap(noisy.reset))(keys).pipeline_state.data
  np.testing.assert_array_equal(np.asarray(plain.qpos[:, :7]), np.asarray(moved.qpos[:, :7]))
  joints = np.asarray(moved.qpos[:, 7:] - plain.qpos[:, 7:])
  assert np.abs(joints).max() <= 0.1 + 1e-6 and joints.std() > 0.03
  assert not np.asarray(plain.qvel).any()
  assert 0.1 < np.abs(np.asarray(moved.qvel)).max() <= 0.2 + 1e-6


def test_a_focus_share_of_starts_comes_from_the_focus_range_and_the_rest_stay_the_papers(fns):
  keys = jax.random.split(jax.random.PRNGKey(6), 32)
  plain = fns["vreset"](keys).pipeline_state
  focused = E.make(terrain="jump", difficulty=1.0, depth="off", start_x_focus=(0.1, 0.3),
                   start_x_focus_share=0.5)
  mixed = jax.jit(jax.vmap(focused.reset))(keys).pipeline_state
  moved = np.asarray(mixed.data.qpos[:, 0]) != np.asarray(plain.data.qpos[:, 0])
  assert 6 <= moved.sum() <= 26
  before = np.asarray(mixed.terrain.artifact_start[:, 0] - mixed.data.qpos[:, 0])
  assert before[moved].min() >= 0.1 - 1e-5 and before[moved].max() <= 0.3 + 1e-5
  np.testing.assert_array_equal(np.asarray(mixed.data.qpos[~moved]), np.asarray(plain.data.qpos[~moved]))


def test_start_states_are_placed_before_the_artifact_and_mixed_by_share(fns, tmp_path):
  """A snapshot saved relative to one terrain starts the robot in the same pose and motion, at the
  same offset from another terrain's artifact; share 0.5 mixes snapshots with the nominal starts."""
  keys = jax.random.split(jax.random.PRNGKey(3), 8)
  plain = fns["vreset"](keys).pipeline_state
  env = E.make(terrain="jump", difficulty=1.0, depth="off")
  qpos = plain.data.qpos.at[:, 7:].add(0.2).at[:, 2].add(0.05)   # a bent, lifted stance
  qvel = jnp.broadcast_to(jnp.linspace(-1.0, 1.0, env.mj_model.nv), plain.data.qvel.shape)
  relative = SS.to_relative(qpos, plain.terrain.heights, plain.terrain.artifact_start[:, 0], env.grid)
  path = SS.save(tmp_path / "states.npz", SS.Snapshots(np.asarray(relative[:1]), np.asarray(qvel[:1]),
                                                      np.array([0.3]), np.array([[0.0, 1.0]])))
  only = E.make(terrain="jump", difficulty=0.6, depth="off", start_states=str(path),
                start_states_share=1.0)
  other = jax.jit(jax.vmap(only.reset))(jax.random.split(jax.random.PRNGKey(4), 4)).pipeline_state
  # Mid-stride: the gait's clock and swing flags as stored, not a standing start's.
  np.testing.assert_allclose(np.asarray(other.phase), 0.3, atol=1e-6)
  np.testing.assert_array_equal(np.asarray(other.swing), [[0.0, 1.0]] * 4)
  offset = float(qpos[0, 0] - plain.terrain.artifact_start[0, 0])
  np.testing.assert_allclose(np.asarray(other.data.qpos[:, 0] - other.terrain.artifact_start[:, 0]),
                             offset, atol=1e-5)
  np.testing.assert_allclose(np.asarray(other.data.qpos[:, 1:]),
                             np.broadcast_to(np.asarray(qpos[0, 1:]), (4, env.mj_model.nq - 1)),
                             atol=1e-5)   # the ground before the block is at 0 on both terrains
  np.testing.assert_allclose(np.asarray(other.data.qvel), np.asarray(qvel[:4]), atol=1e-6)
  np.testing.assert_allclose(np.asarray(other.start_x), np.asarray(other.data.qpos[:, 0]))
  half = E.make(terrain="jump", difficulty=1.0, depth="off", start_states=f"{path},{path}",
                start_states_share=0.5)   # two files, concatenated
  mixed = jax.jit(jax.vmap(half.reset))(jax.random.split(jax.random.PRNGKey(5), 32)).pipeline_state
  from_snapshot = np.abs(np.asarray(mixed.data.qvel)).max(axis=1) > 0.5
  assert 6 <= from_snapshot.sum() <= 26
  nominal = np.asarray(mixed.data.qpos[~from_snapshot, 7:])
  np.testing.assert_allclose(nominal, np.broadcast_to(np.asarray(plain.data.qpos[0, 7:]), nominal.shape))
  np.testing.assert_array_equal(np.asarray(mixed.swing[~from_snapshot]), [[1.0, 0.0]] * int((~from_snapshot).sum()))
  # A file without clock and swing flags (saved before they were kept) starts them standing.
  bare = SS.save(tmp_path / "bare.npz", SS.Snapshots(np.asarray(relative[:1]), np.asarray(qvel[:1])))
  loaded = SS.load(f"{path},{bare}", env.mj_model.nq, env.mj_model.nv)
  np.testing.assert_allclose(np.asarray(loaded.phase), [0.3, 0.0], atol=1e-6)
  np.testing.assert_array_equal(np.asarray(loaded.swing), [[0.0, 1.0], [1.0, 0.0]])


def test_select_keeps_the_roles_states_every_nth_step_while_running():
  horizon, envs = 6, 2
  role = np.full((horizon, envs), 1)
  role[:2, 0] = 0                                   # env 0: walk for 2 steps, then setup
  qpos = np.arange(horizon * envs, dtype=float).reshape(horizon, envs, 1) * np.ones(3)
  recorded = dict(role=role, qpos=qpos, qvel=qpos[..., :2])
  picked = SS.select(recorded, steps=np.array([6, 3]), every=2)
  # env 0: steps 2, 4 (setup, even); env 1: steps 0, 2 (its episode ran 3 steps)
  assert sorted(picked.qpos[:, 0].tolist()) == [1.0, 4.0, 5.0, 8.0]
  assert picked.qvel.shape == (4, 2)


def test_select_before_switch_keeps_each_switch_state_and_the_steps_before_it():
  horizon, envs = 8, 3
  role = np.zeros((horizon, envs), int)
  role[2:, 0], role[5:, 0] = 1, 2          # env 0: setup from step 2, switches at step 5
  role[1:, 1] = 1                          # env 1: never switches
  role[0:, 2], role[1:, 2] = 1, 2          # env 2: switches at step 1 (one step before it)
  qpos = np.arange(horizon * envs, dtype=float).reshape(horizon, envs, 1) * np.ones(3)
  recorded = dict(role=role, qpos=qpos, qvel=qpos[..., :2])
  picked = SS.select(recorded, steps=np.array([8, 8, 8]), every=3, before_switch=2)
  # env 0: steps 3, 4, 5 (qpos 9, 12, 15); env 2: steps 0, 1 (qpos 2, 5); `every` does not apply
  assert sorted(picked.qpos[:, 0].tolist()) == [2.0, 5.0, 9.0, 12.0, 15.0]
  # An episode that ended before its switch gives nothing.
  assert len(SS.select(recorded, steps=np.array([5, 8, 8]), every=1, before_switch=2).qpos) == 2
  with pytest.raises(ValueError, match="before_switch must be >= 0, got -1"):
    SS.select(recorded, steps=np.array([8, 8, 8]), every=1, before_switch=-1)


def test_takeovers_keep_each_runs_first_state_of_one_artifacts_setup_policy():
  horizon, envs = 7, 4
  role, pair = np.zeros((horizon, envs), int), np.zeros((horizon, envs), int)
  role[2:, 0], pair[2:, 0] = 1, 1          # env 0: artifact 1's setup from step 2
  role[1:4, 1], pair[1:4, 1] = 1, 0        # env 1: artifact 0's setup, then its target and
  role[4:, 1] = 2                          #   artifact 1's setup from step 5
  role[5:, 1], pair[5:, 1] = 1, 1
  role[3:, 2], pair[3:, 2] = 1, 1          # env 2: reaches it at step 3, after its episode ended
  role[4:, 3], pair[4:, 3] = 2, 1          # env 3: its setup policy switches at detection, step 4
  qpos = np.arange(horizon * envs, dtype=float).reshape(horizon, envs, 1) * np.ones(3)
  recorded = dict(role=role, pair=pair, qpos=qpos, qvel=qpos[..., :2], phase=qpos[..., 0] / 100,
                  swing=np.ones((horizon, envs, 2)))
  taken = SS.takeovers(recorded, steps=np.array([7, 7, 3, 7]), pair=1)
  # (step 2, env 0), (step 5, env 1), (step 4, env 3)
  assert sorted(taken.qpos[:, 0].tolist()) == [8.0, 19.0, 21.0]
  np.testing.assert_allclose(sorted(taken.phase), [0.08, 0.19, 0.21])
  assert taken.swing.shape == (3, 2)


def test_relocated_moves_and_turns_snapshots_keeping_pose_and_motion(tmp_path):
  """Distance and heading drawn in the asked ranges; in the robot's heading frame the base velocity,
  the tilt (the body's up axis) and everything else are as before."""
  import mujoco
  rng = np.random.default_rng(0)
  n = 64
  quat = rng.normal(size=(n, 4)) * np.array([1.0, 0.1, 0.1, 1.0])
  quat /= np.linalg.norm(quat, axis=1, keepdims=True)
  qpos = np.concatenate([rng.normal(size=(n, 3)), quat, rng.normal(size=(n, 12))], axis=1)
  qvel = rng.normal(size=(n, 18))
  source = SS.save(tmp_path / "in.npz", SS.Snapshots(qpos, qvel))
  out = tmp_path / "out.npz"
  assert SS.main([str(source), str(out), "--before", "0.5", "0.9", "--yaw", "0.3", "--seed", "1"]) == 0
  moved = SS.read(out)
  assert np.all((-0.9 <= moved.qpos[:, 0]) & (moved.qpos[:, 0] <= -0.5))
  yaw_old, yaw_new = (RS.yaw_of(qpos[:, 3:7]),
                      RS.yaw_of(moved.qpos[:, 3:7].astype(np.float64)))
  assert np.all(np.abs(yaw_new) <= 0.3 + 1e-5) and np.ptp(yaw_new) > 0.4
  np.testing.assert_allclose(np.linalg.norm(moved.qpos[:, 3:7], axis=1), 1.0, atol=1e-6)
  np.testing.assert_allclose(moved.qpos[:, 1:3], qpos[:, 1:3], atol=1e-6)
  np.testing.assert_allclose(moved.qpos[:, 7:], qpos[:, 7:], atol=1e-6)
  np.testing.assert_allclose(moved.qvel[:, 2:], qvel[:, 2:], atol=1e-6)

  def heading_frame(v, yaw):   # world xy velocity seen from the robot's heading
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]], axis=1)
  np.testing.assert_allclose(heading_frame(moved.qvel, yaw_new), heading_frame(qvel, yaw_old), atol=1e-5)

  def up_axis(q):
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(q, np.float64))
    return mat.reshape(3, 3)[:, 2]
  for i in range(0, n, 8):
    np.testing.assert_allclose(up_axis(moved.qpos[i, 3:7])[2], up_axis(qpos[i, 3:7])[2], atol=1e-5)
  with pytest.raises(ValueError, match=r"before must be .*\(0.9, 0.5\)"):
    SS.relocated(SS.Snapshots(qpos, qvel), 0, (0.9, 0.5), 0.3)
  with pytest.raises(ValueError, match="yaw must be in"):
    SS.relocated(SS.Snapshots(qpos, qvel), 0, (0.5, 0.9), -1.0)
  with pytest.raises(ValueError, match=r"got \(64, 3\)"):
    SS.relocated(SS.Snapshots(qpos[:, :3], qvel), 0, (0.5, 0.9), 0.3)


def test_bad_start_states_are_named(tmp_path):
  with pytest.raises(ValueError, match="start_states_share=0.5 needs config.start_states"):
    E.make(start_states_share=0.5)
  with pytest.raises(ValueError, match="start_states_share must be in"):
    E.make(start_states="x.npz", start_states_share=1.5)
  with pytest.raises(ValueError, match="start_x_focus_share must be in"):
    E.make(start_x_focus=(0.0, 0.3), start_x_focus_share=-0.1)
  with pytest.raises(ValueError, match=r"start_x_focus must be .* got \(0.5, 3.0\)"):
    E.make(start_x_focus=(0.5, 3.0), start_x_focus_share=0.3)
  with pytest.raises(FileNotFoundError, match="missing.npz"):
    E.make(depth="off", start_states=str(tmp_path / "missing.npz"), start_states_share=0.5)
  np.savez(tmp_path / "short.npz", qpos=np.zeros((3, 7)), qvel=np.zeros((3, 18)))
  with pytest.raises(ValueError, match=r"qpos \(3, 7\).*\(N, 19\)"):
    E.make(depth="off", start_states=str(tmp_path / "short.npz"), start_states_share=0.5)


def test_gait_amplitude_action_scales_the_walk_gaits_swing():
  """The extra action: a >= 0 keeps the gait (the same physics as without it), a = -1 the stance."""
  params = reference.default_params()
  phase = jnp.asarray(0.3)   # mid-swing of the right leg
  gait, still = reference.joint_targets(phase, params), reference.stance(params)
  half = params.copy_and_resolve_references()
  for key in ("hip_amplitude", "hip_lift", "swing_knee"):
    half[key] *= 0.4
  np.testing.assert_allclose(still + 0.4 * (gait - still), reference.joint_targets(phase, half), atol=1e-6)
  assert float(jnp.max(jnp.abs(gait - still))) > 0.5      # the swing the residual cannot cancel

  cfg = env_config_lib.default_config()
  cfg.actuation.mode, cfg.depth = "pd_residual", "off"
  plain = E.BipedEnv(cfg)
  cfg.gait_amplitude_action = True
  gaited = E.BipedEnv(cfg)
  assert (plain.action_size, gaited.action_size) == (12, 13)
  key, residual = jax.random.PRNGKey(6), 0.3 * jnp.ones(12)
  start = jax.jit(plain.reset)(key)
  plain_q = jax.jit(plain.step)(start, residual).pipeline_state.data.qpos
  step = jax.jit(gaited.step)
  kept = step(start, jnp.append(residual, 0.5)).pipeline_state.data.qpos
  stood = step(start, jnp.append(residual, -1.0)).pipeline_state.data.qpos
  np.testing.assert_array_equal(np.asarray(kept), np.asarray(plain_q))
  assert not np.allclose(np.asarray(stood), np.asarray(plain_q))
  with pytest.raises(ValueError, match="'jump'"):
    E.make(gait_amplitude_action=True, reference=dict(motion="jump", duration=1.6, time_scale=1.0))


def test_heading_hold_steers_only_the_walk_role_and_only_when_turned():
  """With a heading hold, a turned robot's step after a hand-back differs under the default role
  from the same step under another role, or before any hand-back (which the hold leaves alone);
  facing the course, the two are the same."""
  cfg = env_config_lib.default_config()
  cfg.actuation.mode, cfg.depth = "pd_residual", "off"
  cfg.heading_hold.stance, cfg.heading_hold.swing = 0.2, 0.2
  env = E.BipedEnv(cfg)
  step = jax.jit(env.step)
  turned = jax.jit(env.reset)(jax.random.PRNGKey(6))
  assert abs(float(RS.yaw_of(turned.pipeline_state.data.qpos[3:7]))) > 0.05
  facing = turned.replace(pipeline_state=turned.pipeline_state.replace(
      data=turned.pipeline_state.data.replace(
          qpos=turned.pipeline_state.data.qpos.at[3:7].set(jnp.array([1.0, 0.0, 0.0, 0.0])))))

  def qpos_after(start, role, returned=True, step=step):
    start = start.replace(info={**start.info, "role": jnp.asarray(role, jnp.int32),
                                "returned": jnp.asarray(returned)})
    return np.asarray(step(start, jnp.zeros(12)).pipeline_state.data.qpos)

  unsteered = qpos_after(turned, controller.SETUP)
  assert not np.allclose(qpos_after(turned, controller.DEFAULT), unsteered)
  np.testing.assert_array_equal(qpos_after(turned, controller.DEFAULT, returned=False), unsteered)
  np.testing.assert_array_equal(qpos_after(facing, controller.DEFAULT),
                                qpos_after(facing, controller.SETUP))
  # Held throughout (from_handback False, a target's own env, with no roles in its info): steered
  # as the walk after a hand-back is.
  cfg.heading_hold.from_handback = False
  throughout = jax.jit(E.BipedEnv(cfg).step)(turned, jnp.zeros(12)).pipeline_state.data.qpos
  np.testing.assert_allclose(np.asarray(throughout), qpos_after(turned, controller.DEFAULT), atol=1e-6)
  # roles "gait": whichever role acts on the walking gait is steered, hand-back or not, and never
  # a keyframed motion (the jump's), whose legs do not follow the gait's swing and stance.
  cfg.heading_hold.roles = "gait"
  gait_step = jax.jit(E.BipedEnv(cfg).step)
  np.testing.assert_allclose(qpos_after(turned, controller.SETUP, returned=False, step=gait_step),
                             qpos_after(turned, controller.DEFAULT), atol=1e-6)
  cfg.target_references = {"jump": reference.motion_params("jump"), "gaps": reference.default_params()}
  assert np.asarray(E.BipedEnv(cfg)._gait_motions).tolist() == [True, True, False]   # walk, gaps, jump
  cfg.heading_hold.roles = "setup"
  with pytest.raises(ValueError, match="heading_hold.roles must be one of \\['walk', 'gait'\\], got 'setup'"):
    E.BipedEnv(cfg)
  with pytest.raises(ValueError, match="'torque'"):
    E.make(heading_hold=dict(stance=0.2, swing=0.0))


def test_gait_action_scaling_the_residual_blends_the_walk_with_a_stance_hold():
  """gait_action_scales="swing_and_residual": g = 0 gives the stance with no residual whatever the
  policy's residual (a PD hold); a >= 0 the walk policy's residual and gait exactly; the target's
  action and motion are never scaled."""
  params = reference.default_params()
  gait, still = reference.joint_targets(jnp.asarray(0.3), params), reference.stance(params)
  residual = jnp.linspace(-0.8, 0.8, 12)
  for a, walking, want_residual, want_ref in ((-1.0, True, 0.0 * residual, still),
                                              (0.4, True, residual, gait),
                                              (-1.0, False, residual, gait)):
    got_residual, got_ref = actuation.gait_scaled(jnp.append(residual, a), gait, still, jnp.asarray(walking), True)
    np.testing.assert_array_equal(np.asarray(got_residual), np.asarray(want_residual))
    np.testing.assert_allclose(np.asarray(got_ref), np.asarray(want_ref), atol=1e-6)
  half_residual, _ = actuation.gait_scaled(jnp.append(residual, -0.5), gait, still, jnp.asarray(True), True)
  np.testing.assert_allclose(np.asarray(half_residual), 0.5 * np.asarray(residual), atol=1e-7)
  kept_residual, _ = actuation.gait_scaled(jnp.append(residual, -1.0), gait, still, jnp.asarray(True), False)
  np.testing.assert_array_equal(np.asarray(kept_residual), np.asarray(residual))   # "swing"
  with pytest.raises(ValueError, match="'stride'"):
    E.make(gait_amplitude_action=True, gait_action_scales="stride")


def test_contacts_flags_and_prev_contacts_when_standing(env, fns):
  state = fns["reset"](jax.random.PRNGKey(2))
  assert float(state.obs["state"][S["contacts"]].sum()) == 0.0   # placed 2 mm above the ground
  history = []
  for _ in range(30):
    state = fns["step"](state, _hold(env, state))
    history.append(np.asarray(state.obs["state"]))
  vec = history[-1]
  assert np.all(vec[S["contacts"]] == 1.0)            # all 8 sole spheres on the ground
  for prev, now in zip(history[:-1], history[1:]):    # c_{t-1} is the previous step's c_t
    assert np.array_equal(now[S["prev_contacts"]], prev[S["contacts"]])
  # Both feet touched down; the first touchdown of the swing (right) foot flipped the flags once.
  assert list(vec[S["swing"]]) == [0.0, 1.0]
  assert abs(vec[S["pitch"]]) < 0.1 and abs(vec[S["roll"]]) < 0.1
  assert float(state.done) == 0.0


def test_swing_flags_flip_on_touchdown_of_the_swing_foot():
  right_swing = jnp.array([1.0, 0.0])
  none, right, left = jnp.zeros(8), jnp.r_[jnp.ones(4), jnp.zeros(4)], jnp.r_[jnp.zeros(4), jnp.ones(4)]
  # Right (swing) foot touches down: the left foot becomes the swing foot.
  assert list(RS.update_swing(right_swing, right, none)) == [0.0, 1.0]
  # The stance foot touching down does not flip; nor does a foot that stays in contact.
  assert list(RS.update_swing(right_swing, left, none)) == [1.0, 0.0]
  assert list(RS.update_swing(right_swing, right, right)) == [1.0, 0.0]
  # One sphere is enough for a touchdown.
  one = jnp.zeros(8).at[6].set(1.0)
  assert list(RS.update_swing(jnp.array([0.0, 1.0]), one, none)) == [1.0, 0.0]


def test_height_is_measured_above_the_block(env):
  ter = T.make_single(jax.random.PRNGKey(0), T.terrain_code("jump"), 1.0)
  qpos = np.zeros(env.mj_model.nq)
  qpos[[0, 2, 3]] = [T.ARTIFACT_X0 + 0.15, 0.5 + 1.0, 1.0]   # over the 0.5 m block
  vec = RS.build(jnp.asarray(qpos), jnp.zeros(env.mj_model.nv), jnp.zeros(8), jnp.zeros(8),
                 jnp.array([1.0, 0.0]), ter.heights, env.grid, env.idx)
  assert float(vec[S["height"]]) == pytest.approx(1.0, abs=1e-5)
  qpos[0] = T.ARTIFACT_X0 - 0.5                                  # in front of it
  vec = RS.build(jnp.asarray(qpos), jnp.zeros(env.mj_model.nv), jnp.zeros(8), jnp.zeros(8),
                 jnp.array([1.0, 0.0]), ter.heights, env.grid, env.idx)
  assert float(vec[S["height"]]) == pytest.approx(1.5, abs=1e-5)


def test_velocities_are_in_heading_and_body_frames(env):
  ter = T.make_single(jax.random.PRNGKey(0), T.FLAT, 0.0)
  yaw = 0.7
  qpos = np.zeros(env.mj_model.nq)
  qpos[[2, 3, 6]] = [1.0, np.cos(yaw / 2), np.sin(yaw / 2)]
  qvel = np.zeros(env.mj_model.nv)
  qvel[0:2] = [np.cos(yaw), np.sin(yaw)]   # 1 m/s along the heading, in world coordinates
  qvel[5] = 0.4                            # yaw rate (body frame)
  vec = np.asarray(RS.build(jnp.asarray(qpos), jnp.asarray(qvel), jnp.zeros(8), jnp.zeros(8),
                            jnp.array([1.0, 0.0]), ter.heights, env.grid, env.idx))
  assert np.allclose(vec[S["lin_vel"]], [1.0, 0.0, 0.0], atol=1e-5)
  assert np.allclose(vec[S["ang_vel"]], [0.0, 0.0, 0.4], atol=1e-6)


def test_depth_refreshes_at_20hz_and_is_gimballed(env, fns):
  state = fns["reset"](jax.random.PRNGKey(3))
  frames = []
  for _ in range(6):
    state = fns["step"](state, jnp.zeros(12))
    frames.append(np.asarray(state.obs["pixels/depth"]))
  # substeps=2: a new frame every 3 policy steps (every 6 physics steps), held in between.
  assert np.array_equal(frames[0], frames[1])
  assert np.array_equal(frames[3], frames[4])
  assert not np.array_equal(frames[1], frames[2]) and not np.array_equal(frames[4], frames[5])
  sim = state.pipeline_state
  render = jax.jit(env.render_depth)
  level = render(sim)
  tilt = 0.3
  q = sim.data.qpos
  # Roll the base by 0.3 rad about its x axis: the gimballed camera sees the same image.
  rolled = q.at[3:7].set(jnp.array([q[3] * np.cos(tilt / 2), q[3] * np.sin(tilt / 2),
                                    q[6] * np.sin(tilt / 2), q[6] * np.cos(tilt / 2)]))
  assert np.allclose(np.asarray(render(sim.replace(data=sim.data.replace(qpos=rolled)))),
                     np.asarray(level), atol=2e-3)


def test_batched_depth_wrapper_matches_inline_render():
  """Training's batched depth (its 4x4 block means, as ppo_kwargs wraps it) against each env's own
  render, at reset and at the 20 Hz refresh, held in between."""
  env = E.make(terrain="gaps", depth="external")
  wrapped = training_ppo.wrap(env, episode_length=100, depth_pool=4)
  render = jax.jit(jax.vmap(lambda sim: depth_lib.block_means(env.render_depth(sim), 4)))
  state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(4), 2))
  step = jax.jit(wrapped.step)
  first = np.asarray(state.obs["pixels/depth"])
  assert first.shape == (2, 12, 12, 1)
  assert np.allclose(first, np.asarray(render(state.pipeline_state)))
  state = step(state, jnp.zeros((2, 12)))
  assert np.array_equal(np.asarray(state.obs["pixels/depth"]), first)   # held
  state = step(step(state, jnp.zeros((2, 12))), jnp.zeros((2, 12)))    # 6 physics steps: new frame
  assert np.allclose(np.asarray(state.obs["pixels/depth"]), np.asarray(render(state.pipeline_state)))
  assert not np.array_equal(np.asarray(state.obs["pixels/depth"]), first)


def test_an_ended_episode_does_not_stop_the_other_envs_depth_refresh():
  # rollouts.make_run ends each env's episode at its first done. Env 0 tipped over at the first step
  # must not stop the batch's 20 Hz depth clock, which BatchedDepthWrapper reads from env 0.
  from mjx_setup.sim import rollouts
  env = E.make(terrain="gaps", depth="external")
  pitched = jnp.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0])   # 90 degrees nose down

  def act(tip, state, key):
    sim = state.pipeline_state
    start = sim.physics_steps == 0
    quat = jnp.where((tip & start)[:, None], pitched, sim.data.qpos[:, 3:7])
    state = state.replace(pipeline_state=sim.replace(
        data=sim.data.replace(qpos=sim.data.qpos.at[:, 3:7].set(quat))))
    depth_sum = jnp.sum(state.obs["pixels/depth"], axis=(1, 2, 3))
    state.info.update(depth_sum=depth_sum,
                      first_depth_sum=jnp.where(start, depth_sum, state.info["first_depth_sum"]))
    return jnp.zeros((2, 12)), state

  run = rollouts.make_run(env, act, episodes=2, horizon=12,
                          info={"depth_sum": jnp.zeros(2), "first_depth_sum": jnp.zeros(2)})
  key = jax.random.PRNGKey(5)
  untouched, seen_untouched = run(jnp.array([False, False]), key)
  tipped, seen_tipped = run(jnp.array([True, False]), key)
  assert tipped.fell[0] and tipped.steps[0] == 1 and untouched.steps[0] > 1
  assert seen_untouched["depth_sum"][1] != seen_untouched["first_depth_sum"][1]   # it refreshed
  assert tipped.steps[1] == untouched.steps[1]
  assert seen_tipped["depth_sum"][1] == seen_untouched["depth_sum"][1]


def test_sequence_env_resets_before_the_first_artifact():
  env = E.make(terrain="sequence", depth="off")
  state = jax.jit(env.reset)(jax.random.PRNGKey(5))
  ter = state.pipeline_state.terrain
  assert ter.artifact_type.shape == (5,)
  reading = env.oracle(state.pipeline_state)
  assert int(reading.index) == 0 and int(reading.kind) == int(ter.artifact_type[0])
  assert 0.0 <= float(reading.distance) <= 2.2


@pytest.mark.parametrize("overrides, match", [
    (dict(terrain="lava"), "'lava'"),
    (dict(difficulty=1.2), "difficulty"),
    (dict(depth="sometimes"), "sometimes"),
    (dict(substeps=4), "substeps=4"),
    (dict(colour="red"), "colour"),
    (dict(start_joint_noise=-0.1), "start_joint_noise"),
    (dict(start_x_from="toes"), "start_x_from must be one of .* got 'toes'"),
])
def test_bad_config_is_named(overrides, match):
  with pytest.raises(ValueError, match=match):
    E.make(**overrides)


def test_a_non_finite_action_ends_the_run_as_a_fall_with_a_finite_state(env, fns):
  state = fns["reset"](jax.random.PRNGKey(2))
  good = fns["step"](state, jnp.zeros(env.action_size))
  assert float(good.done) == 0.0 and float(good.metrics["fell"]) == 0.0
  for bad in (jnp.nan, jnp.inf):
    nxt = fns["step"](state, jnp.zeros(env.action_size).at[3].set(bad))
    assert float(nxt.done) == 1.0 and float(nxt.metrics["fell"]) == 1.0
    assert np.isfinite(np.asarray(nxt.obs["state"])).all()
    # It stepped as a zero action would have.
    np.testing.assert_allclose(np.asarray(nxt.pipeline_state.data.qpos),
                               np.asarray(good.pipeline_state.data.qpos), atol=1e-6)


def test_wrong_shapes_are_named(env, fns):
  seq = T.make_sequence(jax.random.PRNGKey(0), 1.0)
  with pytest.raises(ValueError, match=r"\(101, 741\).*\(101, 261\)"):
    env.reset_to(jax.random.PRNGKey(0), seq)
  state = fns["reset"](jax.random.PRNGKey(0))
  with pytest.raises(ValueError, match=r"action has shape \(6,\), expected \(12,\)"):
    env.step(state, jnp.zeros(6))
  with pytest.raises(ValueError, match=r"heights shape \(3, 3\)"):
    robot.set_heights(env.mj_model.__copy__(), np.zeros((3, 3)), env.grid)
