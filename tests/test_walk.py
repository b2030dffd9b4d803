"""The walking pieces: expert motion, walk reward, guided assistance, networks, export."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_setup.policies import export
from mjx_setup.policies import networks
from mjx_setup.sim import actuation
from mjx_setup.sim import assist
from mjx_setup.sim import reference
from mjx_setup.sim import rewards
from mjx_setup.sim import robot
from mjx_setup.sim import robot_state
from mjx_setup.sim import rollouts

REF = reference.default_params()


def q_ref(phase):
  return np.asarray(reference.joint_targets(jnp.asarray(phase, jnp.float32), REF))


def test_expert_motion_is_periodic_symmetric_and_keeps_soles_level():
  np.testing.assert_allclose(q_ref(0.0), q_ref(0.9999), atol=2e-3)
  j = {name: i for i, name in enumerate(robot.JOINTS)}
  for phase in np.linspace(0.0, 0.49, 11):
    right, left = q_ref(phase), q_ref(phase + 0.5)
    np.testing.assert_allclose(right[:6], left[6:], atol=1e-6)   # left mirrors right half a stride on
    for side in ("right", "left"):
      sole_pitch = right[j[f"{side}_hip_y"]] + right[j[f"{side}_knee"]] + right[j[f"{side}_ankle_y"]]
      assert abs(sole_pitch) < 1e-6
  mid_swing = q_ref(0.25)
  assert mid_swing[j["right_knee"]] > mid_swing[j["left_knee"]] + 0.5   # the swing leg folds
  step = 2 * reference.LEG_LENGTH * np.sin(REF.hip_amplitude)
  assert reference.speed(REF) == pytest.approx(step / (REF.period / 2))


def test_phase_clock_ticks_and_snaps_to_the_new_swing_leg():
  dt = 1 / 60
  assert float(reference.advance(0.1, dt, REF, False, jnp.array([1.0, 0.0]))) == pytest.approx(0.1 + dt / REF.period)
  assert float(reference.advance(0.99, 0.05, REF, False, jnp.array([1.0, 0.0]))) == pytest.approx(
      0.99 + 0.05 / REF.period - 1.0, abs=1e-6)
  assert float(reference.advance(0.4, dt, REF, True, jnp.array([0.0, 1.0]))) == 0.5
  assert float(reference.advance(0.8, dt, REF, True, jnp.array([1.0, 0.0]))) == 0.0


def _walk_reward(joint_error=0.0, vx=None, fell=False):
  p = rewards.walk_params()
  s = robot_state.SLICES
  vx = p.speed if vx is None else vx
  state = np.zeros(robot_state.STATE_SIZE, np.float32)
  ref = q_ref(0.3)
  state[s["joint_pos"]] = ref + joint_error
  state[s["lin_vel"]] = [vx, 0.0, 0.0]
  state[s["height"]] = p.base_height
  dt = 1 / 60
  inputs = rewards.RewardInputs(
      state=jnp.asarray(state), prev_state=jnp.asarray(state), action=jnp.zeros(12),
      base_x=jnp.asarray(vx * dt), prev_base_x=jnp.asarray(0.0), dt=dt, fell=jnp.asarray(fell),
      ref_joints=jnp.asarray(ref))
  return rewards.walk(inputs, p)


def test_walk_reward_terms():
  p = rewards.walk_params()
  total, terms = _walk_reward()
  assert set(terms) == {"pose", "forward", "velocity", "upright", "height", "alive", "effort",
                        "lateral", "yaw_rate"}
  for name in ("pose", "forward", "velocity", "upright", "height", "alive"):
    assert float(terms[name]) == pytest.approx(p[name], rel=1e-4), name
  assert float(total) == pytest.approx(sum(float(v) for v in terms.values()))
  _, off_pose = _walk_reward(joint_error=0.2)
  assert float(off_pose["pose"]) < 0.5 * p.pose          # 12 joints 0.2 rad off
  _, slow = _walk_reward(vx=0.0)
  assert float(slow["forward"]) == 0.0 and float(slow["velocity"]) < 0.01
  _, fell = _walk_reward(fell=True)
  assert float(fell["alive"]) == 0.0


def test_assist_forces_pull_toward_the_reference():
  model = robot.load_model()
  idx = robot.indices(model)
  gear = jnp.asarray(model.actuator_gear[:, 0])
  params = assist.default_params()
  qpos = jnp.asarray(model.qpos0).at[3:7].set(jnp.array([1.0, 0.0, 0.0, 0.0]))
  qvel = jnp.zeros(model.nv)
  ref = jnp.asarray(q_ref(0.25))
  f = np.asarray(assist.forces(qpos, qvel, 0.9, ref, 0.8, 1.0, gear, idx, params))
  error = np.asarray(ref) - np.asarray(qpos)[idx.qpos_joints]
  np.testing.assert_allclose(f[idx.qvel_joints], np.asarray(gear) * params.joint_kp * error, rtol=1e-5)
  assert f[0] == pytest.approx(params.speed_kp * 0.8)          # push forward when standing still
  assert f[2] == pytest.approx(params.height_kp * 0.1)         # lift when 0.1 m low
  np.testing.assert_allclose(f[3:6], 0.0, atol=1e-6)           # level and not turning: no torque


OBS_SIZE = {"state": (robot_state.STATE_SIZE,), "pixels/depth": (48, 48, 1)}


@pytest.fixture(scope="module")
def policy_and_inputs():
  from brax.training.acme import running_statistics
  nets = networks.make_ppo_networks(OBS_SIZE, 12, running_statistics.normalize,
                                    policy_hidden_layer_sizes=(32, 32), value_hidden_layer_sizes=(16,))
  k = jax.random.split(jax.random.PRNGKey(1), 5)
  params = nets.policy_network.init(k[0])
  # Non-trivial normaliser: as if it had seen data.
  stats = running_statistics.init_state({"state": jax.ShapeDtypeStruct((51,), jnp.float32)})
  batch = {"state": 3.0 * jax.random.normal(k[1], (64, 51)) + 1.0}
  normalizer = running_statistics.update(stats, batch)
  obs = {"state": 2.0 * jax.random.normal(k[2], (16, 51)),
         "pixels/depth": jax.random.uniform(k[3], (16, 48, 48, 1))}
  return nets, normalizer, params, obs


def test_networks_see_state_and_depth(policy_and_inputs):
  nets, normalizer, params, obs = policy_and_inputs
  out = nets.policy_network.apply(normalizer, params, obs)
  assert out.shape == (16, 24)
  dark = nets.policy_network.apply(normalizer, params, {**obs, "pixels/depth": jnp.zeros((16, 48, 48, 1))})
  assert float(jnp.abs(out - dark).max()) > 1e-3   # the image changes the action
  value = nets.value_network.init(jax.random.PRNGKey(2))
  assert nets.value_network.apply(normalizer, value, obs).shape == (16,)


def test_networks_on_the_training_env_s_pooled_depth_act_as_on_the_image(policy_and_inputs):
  """Training hands the networks the depth image's 4x4 block means and builds them with
  depth_pool 1 (training/ppo.py); the params and the actions are those of the saved networks,
  which pool the 48x48 image themselves."""
  from brax.training.acme import running_statistics
  from mjx_setup.sim import depth as depth_lib
  nets, normalizer, params, obs = policy_and_inputs
  pooled = {**obs, "pixels/depth": depth_lib.block_means(obs["pixels/depth"], 4)}
  assert pooled["pixels/depth"].shape == (16, 12, 12, 1)
  pooled_nets = networks.make_ppo_networks(
      {**OBS_SIZE, "pixels/depth": (12, 12, 1)}, 12, running_statistics.normalize,
      policy_hidden_layer_sizes=(32, 32), value_hidden_layer_sizes=(16,), depth_pool=1)
  assert (jax.tree.map(jnp.shape, pooled_nets.policy_network.init(jax.random.PRNGKey(0)))
          == jax.tree.map(jnp.shape, params))
  np.testing.assert_allclose(pooled_nets.policy_network.apply(normalizer, params, pooled),
                             nets.policy_network.apply(normalizer, params, obs), atol=1e-6)
  with pytest.raises(ValueError, match="depth_pool=5 must divide the depth image's 48x48"):
    depth_lib.block_means(obs["pixels/depth"], 5)


def test_export_numpy_and_onnx_match_jax(policy_and_inputs, tmp_path):
  ort = pytest.importorskip("onnxruntime")
  import onnx
  nets, normalizer, params, obs = policy_and_inputs
  expected = np.asarray(jnp.tanh(nets.policy_network.apply(normalizer, params, obs)[:, :12]))
  arrays = export.policy_arrays(normalizer, params, depth_pool=4)
  np.savez(tmp_path / export.NPZ, **arrays)
  numpy_actions = export.NumpyPolicy(tmp_path / export.NPZ)(obs["state"], obs["pixels/depth"])
  np.testing.assert_allclose(numpy_actions, expected, atol=1e-5)
  onnx.save(export.to_onnx(arrays), str(tmp_path / export.ONNX))
  session = ort.InferenceSession(str(tmp_path / export.ONNX), providers=["CPUExecutionProvider"])
  (onnx_actions,) = session.run(["action"], {"state": np.asarray(obs["state"]),
                                             "depth": np.asarray(obs["pixels/depth"])})
  np.testing.assert_allclose(onnx_actions, expected, atol=1e-5)
  with pytest.raises(FileNotFoundError, match="nope.npz"):
    export.NumpyPolicy(tmp_path / "nope.npz")
  with pytest.raises(ValueError, match="no switch output"):
    export.NumpyPolicy(tmp_path / export.NPZ).switch_logit(obs["state"], obs["pixels/depth"])


def test_a_setup_policys_switch_logit_exports_beside_its_actions(policy_and_inputs, tmp_path):
  ort = pytest.importorskip("onnxruntime")
  import onnx
  from mjx_setup.policies import controller
  _, normalizer, params, obs = policy_and_inputs
  # A switch column that reads the features (not the constant one a fresh setup policy has).
  with_switch = controller.with_switch_output(params, logit=0.3)
  last = networks.output_layer(with_switch)
  kernel = last["kernel"].at[:, -1].set(jax.random.normal(jax.random.PRNGKey(7), last["kernel"][:, -1].shape))
  setup = networks.with_output_layer(with_switch, kernel, last["bias"])
  from brax.training.acme import running_statistics
  setup_nets = networks.make_ppo_networks(OBS_SIZE, 12, running_statistics.normalize,
                                          policy_hidden_layer_sizes=(32, 32),
                                          value_hidden_layer_sizes=(16,), switch_output=True)
  outputs = np.asarray(setup_nets.policy_network.apply(normalizer, setup, obs))
  assert outputs.shape == (16, 25)
  arrays = export.policy_arrays(normalizer, setup, depth_pool=4)
  policy = export.NumpyPolicy.from_arrays(arrays)
  np.testing.assert_allclose(policy(obs["state"], obs["pixels/depth"]), np.tanh(outputs[:, :12]), atol=1e-5)
  np.testing.assert_allclose(policy.switch_logit(obs["state"], obs["pixels/depth"]), outputs[:, -1], atol=1e-4)
  assert np.ptp(outputs[:, -1]) > 0.1   # it depends on the observation
  onnx.save(export.to_onnx(arrays), str(tmp_path / export.ONNX))
  session = ort.InferenceSession(str(tmp_path / export.ONNX), providers=["CPUExecutionProvider"])
  actions, logits = session.run(["action", "switch_logit"], {"state": np.asarray(obs["state"]),
                                                             "depth": np.asarray(obs["pixels/depth"])})
  np.testing.assert_allclose(actions, np.tanh(outputs[:, :12]), atol=1e-5)
  np.testing.assert_allclose(logits, outputs[:, -1], atol=1e-4)


def test_motor_command_modes():
  p = actuation.default_params()
  rng = np.random.default_rng(0)
  action, ref, q, qdot = (rng.normal(size=12).astype(np.float32) for _ in range(4))
  np.testing.assert_array_equal(actuation.motor_command(2 * action, ref, q, qdot, p),
                                np.clip(2 * action, -1, 1))              # torque: the action itself
  p.mode = "pd_residual"
  np.testing.assert_allclose(actuation.motor_command(np.zeros(12), ref, ref, np.zeros(12), p), 0.0)
  small = 0.01 * action                                                  # unsaturated: exact PD law
  expected = p.kp * (ref + p.residual_scale * small - q * 0.01 - ref) - p.kd * 0.01 * qdot
  np.testing.assert_allclose(actuation.motor_command(small, ref, ref + 0.01 * q, 0.01 * qdot, p),
                             expected, rtol=1e-5, atol=1e-7)
  big = actuation.motor_command(action, ref, q + 5.0, qdot, p)
  assert np.all(big == -1.0)                                             # within the torque limits
  np.testing.assert_allclose(np.asarray(actuation.motor_command(jnp.asarray(action), ref, q, qdot, p)),
                             actuation.motor_command(action, ref, q, qdot, p), rtol=1e-6)
  p.mode = "position"
  with pytest.raises(ValueError, match="'position'"):
    actuation.check(p)


def test_heading_hold_turns_the_stance_hip_back_and_points_the_swing_foot():
  """heading_held moves only the hip-yaw targets, by +stance * yaw (stance leg) and -swing * yaw
  (swing leg), NumPy and jax alike; the config check names a bad gain or an action space without
  PD targets."""
  hold = actuation.default_heading_hold()
  hold.stance, hold.swing = 0.2, 0.3
  ref = np.linspace(-0.5, 0.5, 12).astype(np.float32)
  right_swings = np.array([1.0, 0.0])
  got = actuation.heading_held(ref, 0.4, right_swings, hold)
  hip = {side: robot.JOINTS.index(f"{side}_hip_z") for side in robot.SIDES}
  want = ref.copy()
  want[hip["right"]] -= 0.3 * 0.4     # the swing foot points back toward the course
  want[hip["left"]] += 0.2 * 0.4      # the stance hip turns the pelvis back
  np.testing.assert_allclose(got, want, atol=1e-7)
  np.testing.assert_array_equal(actuation.heading_held(ref, 0.0, right_swings, hold), ref)
  np.testing.assert_allclose(np.asarray(actuation.heading_held(jnp.asarray(ref), jnp.float32(0.4),
                                                               jnp.asarray(right_swings), hold)),
                             got, atol=1e-6)
  params = actuation.default_params()
  params.mode = "pd_residual"
  actuation.check_heading_hold(hold, params)
  with pytest.raises(ValueError, match="'torque'"):
    actuation.check_heading_hold(hold, actuation.default_params())
  hold.swing = -0.1
  with pytest.raises(ValueError, match="-0.1"):
    actuation.check_heading_hold(hold, params)


@pytest.fixture(scope="module")
def flat_env():
  """The walk policy's actuation: PD offsets from the expert motion (zero action = follow it)."""
  from mjx_setup.sim import env as env_lib
  from mjx_setup.sim import env_config as env_config_lib
  config = env_config_lib.default_config()
  config.actuation.mode = "pd_residual"
  return env_lib.make(config, terrain="flat", depth="off")


@pytest.fixture(scope="module")
def zero_torque_rollout(flat_env):
  """x travelled and first fall step of 4 envs under zero actions, at an assistance level."""
  from mjx_setup.sim import env as env_lib
  venv = env_lib.vmapped(flat_env)

  @jax.jit
  def rollout(level):
    state = venv.reset(rollouts.start_keys(jax.random.PRNGKey(0), 4))
    state.info["assist"] = jnp.full((4,), level)

    def body(s, _):
      s = venv.step(s, jnp.zeros((4, 12)))
      return s, (s.pipeline_state.data.qpos[:, 0], s.metrics["fell"])

    _, (x, fell) = jax.lax.scan(body, state, None, length=240)
    return x[-1] - state.pipeline_state.data.qpos[:, 0], fell

  def run(level):
    travelled, fell = rollout(jnp.float32(level))
    fell = np.asarray(fell) > 0
    return np.asarray(travelled), np.where(fell.any(0), fell.argmax(0) + 1, 0)
  return run


def test_full_assistance_carries_the_expert_motion_the_open_loop_one_falls(zero_torque_rollout):
  travelled, first_fall = zero_torque_rollout(1.0)
  assert (first_fall == 0).all(), first_fall                  # 4 s without a fall
  assert travelled.min() > 0.5 * reference.speed(REF) * 4.0   # at least half the reference pace
  _, unassisted_fall = zero_torque_rollout(0.0)
  # The PD-tracked expert motion alone has no balance feedback: the policy has to add it.
  assert (unassisted_fall > 0).all()


def test_native_c_replay_falls_where_mjx_falls(flat_env, zero_torque_rollout):
  from mjx_setup.evaluation import replay
  _, mjx_fall = zero_torque_rollout(0.0)
  end_x = {}
  # Same PD law, phase clock and starts in C. A fall is chaotic, and once the feet chatter the
  # engines part (C makes one contact per sole sphere where MJX makes up to 4: tests/test_physics.py).
  # At the model's 3 solver iterations, as MJX runs them, the mean fall step is within 10% and each
  # within 20%. Converged, C's open-loop fall comes earlier (mean step 54.5 against MJX's 66.5 on
  # these starts): MJX's truncated solve is not the converged one, so within 25% and 35%.
  for solver, mean_tol, each_tol in (("model", 0.1, 0.2), ("converged", 0.25, 0.35)):
    result, switches = replay.replay(flat_env, lambda state, depth: np.zeros((1, 12)),
                                     jax.random.PRNGKey(0), episodes=4, horizon=240, solver=solver)
    assert switches == {}   # a lone policy: no roles
    assert result.fell.all() and not result.success.any()
    assert abs(result.steps.mean() - mjx_fall.mean()) < mean_tol * mjx_fall.mean(), (
        solver, result.steps, mjx_fall)
    np.testing.assert_allclose(result.steps, mjx_fall, rtol=each_tol, err_msg=solver)
    end_x[solver] = result.end_x
  # The setting reaches the C model: converged and truncated falls end apart.
  assert not np.allclose(end_x["converged"], end_x["model"], atol=1e-6), end_x


def test_native_c_replay_names_a_bad_solver(flat_env):
  from mjx_setup.evaluation import replay
  with pytest.raises(ValueError, match="'fast'"):
    replay.replay(flat_env, lambda state, depth: np.zeros((1, 12)), jax.random.PRNGKey(0),
                  episodes=1, horizon=1, solver="fast")


def test_native_c_observation_matches_mjx_at_reset(flat_env):
  import mujoco
  from mjx_setup.evaluation import replay
  env = replay.env_lib.make(terrain="jump", depth="inline")   # an artifact in view
  state = jax.jit(env.reset)(jax.random.PRNGKey(3))
  sim = state.pipeline_state
  model = robot.load_model(env.grid)
  robot.set_heights(model, np.asarray(sim.terrain.heights), env.grid)
  data = mujoco.MjData(model)
  data.qpos[:] = np.asarray(sim.data.qpos)
  mujoco.mj_forward(model, data)
  contacts = replay._contacts(data, np.asarray(env.idx.contact_geoms))
  vec = robot_state.build(data.qpos, data.qvel, contacts, contacts, np.asarray(sim.swing),
                          np.asarray(sim.terrain.heights), env.grid, env.idx)
  np.testing.assert_allclose(np.asarray(vec), np.asarray(state.obs["state"]), atol=1e-4)
  depth = replay._depth(model, data, env)
  # Block edges grazed between coarse samples miss (see test_depth): 98% of pixels within 0.01.
  assert np.mean(np.abs(depth - np.asarray(state.obs["pixels/depth"])) < 0.01) > 0.98


def test_resetting_the_action_std_keeps_the_mean(policy_and_inputs):
  from mjx_setup.training import ppo as training_ppo
  nets, normalizer, params, obs = policy_and_inputs
  before = nets.policy_network.apply(normalizer, params, obs)
  after = nets.policy_network.apply(normalizer, training_ppo.with_action_std(params, 0.3), obs)
  np.testing.assert_allclose(np.asarray(after[:, :12]), np.asarray(before[:, :12]), rtol=1e-6)
  np.testing.assert_allclose(np.asarray(jax.nn.softplus(after[:, 12:]) + 0.001), 0.3, rtol=1e-5)


def test_native_c_replay_ends_a_target_episode_at_tau_theta_as_mjx_does():
  """A target's success rule in C: tau_theta (past the artifact, both feet down) held for
  settle_steps control steps, its distance measured to the artifact's end. The shipped walk walks
  over a flat (d = 0) block from 0.3-0.5 m before it and settles past it in both engines."""
  from mjx_setup import paths
  from mjx_setup.evaluation import replay
  from mjx_setup.policies import saved
  from mjx_setup.training import config as training_config
  policy, cfg, _ = saved.load_policy(paths.shipped("walk"))
  env = replay.env_lib.make(training_config.eval_env_config(cfg.env), terrain="jump",
                            difficulty=0.0, success="tau_theta", depth="inline", start_x=(0.3, 0.5))
  key = jax.random.PRNGKey(5)
  in_mjx = rollouts.rollout(env, policy, key, episodes=4, horizon=600)
  in_c, _ = replay.replay(env, export.NumpyPolicy.from_checkpoint(paths.shipped("walk")), key,
                          episodes=4, horizon=600)
  for run in (in_mjx, in_c):
    # A run ends at a fall or at success; the walk may fall on the way (96% walk on in MJX).
    assert (run.success | run.fell).all() and run.success.sum() >= 3, (run.success, run.fell)
    # Success needs 30 steps with both feet down past the block, counted while walking on (a few
    # per stride, in double support), and the distance is measured to the block's end.
    assert (run.steps[run.success] > 4 * env.config.settle_steps).all(), run.steps
    np.testing.assert_allclose(run.distance[run.success], 1.0)
  both = in_mjx.success & in_c.success
  np.testing.assert_allclose(in_c.steps[both], in_mjx.steps[both], rtol=0.25)


def test_lateral_heading_hold_aims_back_at_the_centre_line():
  """With a lateral gain the held heading is atan(lateral * y) toward y = 0: a robot on course
  heading but 1 m to the left (y > 0) is steered right, one already aimed back that way is left
  alone, and a negative gain is refused."""
  hold = actuation.heading_hold((0.2, 0.2, 0.5), from_handback=False)
  ref = np.zeros(12, np.float32)
  left_swings = np.array([0.0, 1.0])
  hip = {side: robot.JOINTS.index(f"{side}_hip_z") for side in robot.SIDES}
  steered = actuation.heading_held(ref, 0.0, left_swings, hold, 1.0)
  np.testing.assert_allclose(steered[hip["right"]], 0.2 * np.arctan(0.5), atol=1e-7)   # stance
  np.testing.assert_allclose(steered[hip["left"]], -0.2 * np.arctan(0.5), atol=1e-7)   # swing
  np.testing.assert_allclose(np.asarray(actuation.heading_held(   # the env's jax path alike
      jnp.asarray(ref), jnp.float32(0.0), jnp.asarray(left_swings), hold, jnp.float32(1.0))), steered,
      atol=1e-6)
  aimed = actuation.heading_held(ref, -np.arctan(0.5), left_swings, hold, 1.0)
  np.testing.assert_allclose(aimed, ref, atol=1e-7)
  np.testing.assert_array_equal(actuation.heading_held(ref, 0.3, left_swings, hold),   # no y: heading
                                actuation.heading_held(ref, 0.3, left_swings,
                                                       actuation.heading_hold((0.2, 0.2)), 5.0))
  params = actuation.default_params()
  params.mode = "pd_residual"
  hold.lateral = -0.5
  with pytest.raises(ValueError, match="lateral must be >= 0"):
    actuation.check_heading_hold(hold, params)
