"""The switching system in one jitted batch: roles follow the oracle, tau_phi and tau_theta; "No Setup
Policy" hands to the target at detection; a policy that takes over starts its expert motion anew."""
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.acme import running_statistics

from mjx_setup.policies import controller
from mjx_setup.policies import networks
from mjx_setup.policies import system
from mjx_setup.policies import system_rollout
from mjx_setup.sim import env as env_lib
from mjx_setup.sim import oracle
from mjx_setup.sim import reference
from mjx_setup.sim import robot_state
from mjx_setup.sim import rollouts
from mjx_setup.training import config as training_config


@pytest.fixture(scope="module")
def no_setup_system():
  cfg = system.env_config(training_config.run_config("walk"), training_config.run_config("target", "jump"))
  cfg.depth = "off"
  env = env_lib.BipedEnv(cfg)
  nets = networks.make_ppo_networks(env.observation_size, env.action_size,
                                    running_statistics.normalize, policy_hidden_layer_sizes=(16,),
                                    switch_output=True)
  plain = networks.make_ppo_networks(env.observation_size, env.action_size,
                                     running_statistics.normalize, policy_hidden_layer_sizes=(16,))
  normalizer = running_statistics.init_state(
      {"state": jax.ShapeDtypeStruct(env.observation_size["state"], jnp.float32)})
  walk, target = (plain.policy_network.init(jax.random.PRNGKey(i)) for i in (0, 1))
  policies = controller.stack(
      (normalizer, controller.with_switch_output(walk)),
      (normalizer, controller.with_switch_output(target, system.ALWAYS_SWITCH_LOGIT)),
      (normalizer, controller.with_switch_output(target)))
  setup = system.Setup(policies, nets.policy_network.apply, nets.parametric_action_distribution)
  result, info = system_rollout.rollout(env, setup, jax.random.PRNGKey(0), episodes=8, horizon=30)
  starts = jax.jit(jax.vmap(env.reset))(rollouts.start_keys(jax.random.PRNGKey(0), 8))
  return env, result, info, starts, setup


def test_system_env_is_the_walk_env_on_the_target_terrain():
  cfg = system.env_config(training_config.run_config("walk"), training_config.run_config("target", "jump"))
  assert cfg.terrain == "jump" and cfg.success == "goal" and cfg.start_x == (0.0, 2.2)
  assert cfg.reference.motion == "walk" and cfg.target_references.jump.motion == "jump"
  # A walk policy fine-tuned from snapshots and on focused starts: the system keeps the paper's.
  fine_tuned = training_config.run_config("walk")
  fine_tuned.env.start_states, fine_tuned.env.start_states_share = "handback.npz", 0.5
  fine_tuned.env.start_x_focus, fine_tuned.env.start_x_focus_share = (0.0, 0.4), 0.3
  cfg = system.env_config(fine_tuned, training_config.run_config("target", "jump"))
  assert (cfg.start_states, cfg.start_states_share, cfg.start_x_focus_share) == ("", 0.0, 0.0)
  torque = training_config.run_config("target", "jump")
  torque.env.actuation.mode = "torque"
  with pytest.raises(ValueError, match="one action space"):
    system.env_config(training_config.run_config("walk"), torque)


def test_no_setup_hands_to_the_target_exactly_at_detection(no_setup_system):
  env, result, info, starts, _ = no_setup_system
  sim = starts.pipeline_state
  before = np.asarray(sim.terrain.artifact_start[:, 0] - sim.data.qpos[:, 0])   # start distance
  near = before <= oracle.DETECTION_DISTANCE
  assert near.any() and (~near).any()          # both kinds of start among the 8
  # Detected at the start: the setup slot (always switch) hands over on the first step, there.
  np.testing.assert_allclose(info["switch_x"][near], -before[near], atol=1e-5)
  # Otherwise only once within the detection distance (or never, if it fell before).
  far = info["switch_x"][~near]
  assert np.all(np.isnan(far) | (far >= -oracle.DETECTION_DISTANCE - 1e-5))
  # The forward speed there is the one in the state the switch was decided on: the start's, for
  # a switch on the first step.
  np.testing.assert_array_equal(np.isnan(info["switch_speed"]), np.isnan(info["switch_x"]))
  np.testing.assert_allclose(info["switch_speed"][near],
                             np.asarray(starts.obs["state"][near, system.FORWARD_SPEED]), atol=1e-6)
  assert result.steps.max() <= 30


def test_the_acting_role_picks_the_expert_motion(no_setup_system):
  env = no_setup_system[0]
  phase = jnp.asarray(0.3)
  assert env_lib.motion_names(env.config) == ("walk", "jump")
  walk_joints = env._expert(phase, jnp.asarray(0))[0]    # walk and setup: the gait
  jump_joints = env._expert(phase, jnp.asarray(1))[0]    # the jump's target: its keyframes
  np.testing.assert_allclose(np.asarray(walk_joints),
                             np.asarray(reference.joint_targets(phase, env.config.reference)))
  # The system marks which envs follow the target's motion: the target role of the jump's pair,
  # whose keyframes run their own clock.
  table = system.single_table(env.config)
  assert table.motion == (1,) and table.own_clock == (True,) and table.hands_back == (True,)
  jump = env.config.target_references.jump
  np.testing.assert_allclose(np.asarray(jump_joints),
                             np.asarray(reference.motion(jump).joint_targets(phase, jump)))


def test_a_target_on_a_reshaped_gait_keeps_the_walks_clock():
  """A target walking on its own gait (hurdles: a higher swing) gets that gait while it acts, and
  the switch to it and back keeps the gait's phase; a keyframe target's switch restarts it."""
  walk = training_config.run_config("walk")
  cfg = system.env_config(walk, training_config.run_config("target", "hurdles"))
  cfg.depth = "off"
  env = env_lib.BipedEnv(cfg)
  table = system.single_table(cfg)
  assert table.motion == (1,) and table.own_clock == (False,)
  phase = jnp.asarray(0.3)
  np.testing.assert_allclose(np.asarray(env._expert(phase, jnp.asarray(1))[0]),
                             np.asarray(reference.joint_targets(phase, cfg.target_references.hurdles)))
  assert not np.allclose(env._expert(phase, jnp.asarray(1))[0], env._expert(phase, jnp.asarray(0))[0])
  # Several targets' motions in one env (a sequence): by artifact name, each at its own index.
  cfg.target_references = {"jump": training_config.run_config("target", "jump").env.reference,
                           "hurdles": cfg.target_references.hurdles}
  both = env_lib.BipedEnv(cfg)
  assert env_lib.motion_names(cfg) == ("walk", "hurdles", "jump")
  for index, name in ((1, "hurdles"), (2, "jump")):
    ref = cfg.target_references[name]
    np.testing.assert_allclose(np.asarray(both._expert(phase, jnp.asarray(index))[0]),
                               np.asarray(reference.motion(ref).joint_targets(phase, ref)))
  # The setup policy (engaged on the hurdles, slot 0) fires its switch: the target takes over.
  info = {**system.initial_info(1), "role": jnp.asarray([controller.SETUP]),
          "pair": jnp.asarray([0]), "engaged": jnp.asarray([0])}
  reading = types.SimpleNamespace(index=jnp.asarray([0]), kind=jnp.asarray([table.codes[0]]),
                                  detected=jnp.asarray([True]))
  for table_, restarts in ((table, False), (table._replace(own_clock=(True,)), True)):
    out, restart = system.control_step(table_, info, reading, jnp.asarray([False]),
                                       jnp.asarray([0.3]), jnp.full((1, 1), 5.0),
                                       jnp.asarray([0.0]), jnp.asarray([0.5]))
    assert int(out["role"][0]) == controller.TARGET and int(out["motion"][0]) == 1
    assert bool(restart[0]) == restarts


def test_a_target_trained_under_a_heading_hold_keeps_it_while_it_acts():
  """A target trained with train.py target --heading-hold brings its gains into the system (env
  target_holds, the role table); control_step hands them to the env while that target acts and
  zeros to every other role; the env steers the acting target with them exactly as a hold set to
  steer every gait role would, and a turned robot's step differs from the unsteered one."""
  from mjx_setup.sim import actuation
  gains = (0.2, 0.2, 0.5)
  target = training_config.run_config("target", "hurdles")
  assert system.trained_hold(target) == (0.0, 0.0, 0.0)
  target.env.heading_hold = actuation.heading_hold(gains, from_handback=False)
  cfg = system.env_config(training_config.run_config("walk"), target)
  cfg.depth = "off"
  table = system.single_table(cfg)
  assert table.target_hold == (gains,)
  info = {**system.initial_info(2), "role": jnp.asarray([controller.SETUP] * 2),
          "pair": jnp.asarray([0, 0]), "engaged": jnp.asarray([0, 0])}
  reading = types.SimpleNamespace(index=jnp.asarray([0, 0]), kind=jnp.asarray([table.codes[0]] * 2),
                                  detected=jnp.asarray([True, True]))
  out, _ = system.control_step(table, info, reading, jnp.asarray([False, False]), jnp.asarray([0.3, 0.3]),
                               jnp.asarray([[5.0], [-5.0]]), jnp.asarray([0.0, 0.0]), jnp.asarray([0.5, 0.5]))
  assert np.asarray(out["role"]).tolist() == [controller.TARGET, controller.SETUP]
  np.testing.assert_allclose(np.asarray(out["target_hold"]), [gains, (0.0, 0.0, 0.0)])

  env = env_lib.BipedEnv(cfg)
  start = jax.jit(env.reset)(jax.random.PRNGKey(6))
  assert abs(float(robot_state.yaw_of(start.pipeline_state.data.qpos[3:7]))) > 0.05   # turned
  acting = {**start.info, "role": jnp.asarray(controller.TARGET), "motion": jnp.asarray(1)}
  step = jax.jit(env.step)
  qpos = lambda s: np.asarray(s.pipeline_state.data.qpos)
  own = qpos(step(start.replace(info={**acting, "target_hold": jnp.asarray(gains)}), jnp.zeros(12)))
  unsteered = qpos(step(start.replace(info=acting), jnp.zeros(12)))
  assert not np.allclose(own, unsteered)
  cfg.heading_hold = actuation.heading_hold(gains, roles="gait")
  gait_held = jax.jit(env_lib.BipedEnv(cfg).step)(start.replace(info=acting), jnp.zeros(12))
  np.testing.assert_allclose(own, qpos(gait_held), atol=1e-6)


def test_td_errors_score_the_masked_steps_of_each_episode(no_setup_system):
  from mjx_setup.evaluation import value_check
  env, result, _, _, setup = no_setup_system
  everything = lambda s: jnp.ones(s.done.shape, bool)
  # With V = 0 the TD error is the reward: one per step each episode ran, at the reward's scale.
  td = value_check.td_errors(env, system.act(env, setup), lambda obs: jnp.zeros(obs["state"].shape[0]),
                             lambda s: s.metrics["target_reward"], everything, 0.99,
                             jax.random.PRNGKey(0), 8, 30, system.initial_info(8))
  assert td.size == result.steps.sum()
  assert np.all(np.isfinite(td)) and np.abs(td).max() < 5.0   # per-step jump reward scale
  from mjx_setup.training import setup_rewards
  np.testing.assert_allclose(setup_rewards.awtv_weight(jnp.array([0.0, 1.0, 3.0])),
                             [1.0, 0.85, 0.0], atol=1e-6)


def test_target_hands_back_at_tau_theta_only_once_its_motion_has_run(no_setup_system):
  from typing import NamedTuple
  class Sim(NamedTuple):
    landed: jax.Array
    phase: jax.Array
  env = no_setup_system[0]
  table = system.single_table(env.config)
  assert table.handback_phase == (1.0,)   # the jump's artifact file
  fake = types.SimpleNamespace(tau_theta=lambda sim: sim.landed, config=env.config)
  sims = Sim(landed=jnp.array([True, True, False, True]), phase=jnp.array([0.5, 1.0, 1.0, 0.999]))
  pair = jnp.zeros(4, jnp.int32)
  np.testing.assert_array_equal(system.target_done(fake, table)(sims, pair), [False, True, False, False])
  at_once = table._replace(handback_phase=(0.0,))   # the paper's tau_theta alone
  np.testing.assert_array_equal(system.target_done(fake, at_once)(sims, pair), [True, True, False, True])
  keeps = table._replace(hands_back=(False,))       # a target that keeps control
  np.testing.assert_array_equal(system.target_done(fake, keeps)(sims, pair), [False] * 4)


def test_td_error_bootstraps_on_every_step_but_a_fall():
  from mjx_setup.evaluation import value_check
  # A success ends an evaluation episode but not a training one, so only a fall cuts V(s_t+1).
  td = value_check.td_error(reward=jnp.ones(3), value=jnp.full(3, 10.0), next_value=jnp.full(3, 10.0),
                            fell=jnp.array([0.0, 1.0, 0.0]), gamma=0.9)
  np.testing.assert_allclose(td, [0.0, -9.0, 0.0], atol=1e-6)


def test_sampling_the_switch_alone_keeps_every_roles_mean_torques(no_setup_system):
  env, _, _, starts, setup = no_setup_system
  layer = networks.output_layer(setup.policies.params)
  params = networks.with_output_layer(setup.policies.params, layer["kernel"],
                                      layer["bias"].at[controller.SETUP, -1].set(0.0))   # p = 1/2
  policies = setup.policies._replace(params=params)
  state = starts.replace(info={**starts.info, **system.initial_info(8)})
  near = np.asarray(jax.vmap(env.oracle)(state.pipeline_state).detected)
  act = jax.jit(system.policy_act(env, setup.apply_fn, setup.distribution, (system.SWITCH,)))
  outputs = controller.role_outputs(setup.apply_fn, policies, state.obs)   # the same every seed
  roles = []
  for seed in range(6):
    action, after = act(policies, state, jax.random.PRNGKey(seed))
    role = after.info["role"]
    roles.append(np.asarray(role))
    mean = setup.distribution.mode(controller.select(outputs, role)[:, :-1])
    np.testing.assert_allclose(action, mean, rtol=1e-6, atol=1e-6)
  roles = np.stack(roles)
  # Detected at the start: the setup policy's switch is a coin flip, some go to the target, some stay.
  assert np.all(roles[:, ~near] == controller.DEFAULT)
  assert {controller.SETUP, controller.TARGET} == set(roles[:, near].ravel().tolist())
  assert system.role_indices(["walk", "switch"]) == (controller.DEFAULT, system.SWITCH)
  with pytest.raises(ValueError, match="unknown role 'tau'"):
    system.role_indices(["tau"])


def test_native_c_replay_runs_the_roles_and_hands_over_at_detection(no_setup_system):
  from mjx_setup.evaluation import replay
  env, result, info, starts, setup = no_setup_system
  roles = replay.system_roles(setup, 4, system.single_table(env.config), sample_switch=False)
  # The exported entries give the JAX outputs (the roles' NumPy forward, as in C).
  obs = jax.tree.map(lambda x: x[:3], starts.obs)
  want = controller.role_outputs(setup.apply_fn, setup.policies, obs)
  for entry, policy in enumerate(roles.policies):
    np.testing.assert_allclose(policy._outputs(obs["state"], obs["pixels/depth"]), want[entry],
                               atol=1e-4)
  episodes, switches = replay.replay(env, roles, jax.random.PRNGKey(0), episodes=8, horizon=30)
  sim = starts.pipeline_state
  before = np.asarray(sim.terrain.artifact_start[:, 0] - sim.data.qpos[:, 0])
  near = before <= oracle.DETECTION_DISTANCE
  # In C as in MJX: a start within the detection distance hands to the target on the first step,
  # where it stands; a later switch happens within the detection distance or never.
  np.testing.assert_allclose(switches["switch_x"][near], -before[near], atol=1e-5)
  far = switches["switch_x"][~near]
  assert np.all(np.isnan(far) | (far >= -oracle.DETECTION_DISTANCE - 1e-3))
  np.testing.assert_array_equal(switches["targeted"][:, 0], np.isfinite(switches["switch_x"]))
  np.testing.assert_array_equal(episodes.start_x, result.start_x)
  assert episodes.steps.max() <= 30 and episodes.trajectory.shape[1] == env.mj_model.nq
