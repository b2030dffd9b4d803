"""Setup policies (Algorithm 1): the initialisation surgery, the reward variants, the extended reward's
bookkeeping, the masked PPO loss, and train.py setup / eval.py single end to end on tiny policies."""
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.acme import running_statistics
from brax.training.agents.ppo import losses as brax_losses

from mjx_setup.evaluation import results
from mjx_setup.paths import POLICIES, REPO
from mjx_setup.policies import checkpoints
from mjx_setup.policies import controller
from mjx_setup.policies import networks
from mjx_setup.policies import saved
from mjx_setup.policies import setup as setup_lib
from mjx_setup.sim import start_states
from mjx_setup.training import config as training_config
from mjx_setup.training import ppo as training_ppo
from mjx_setup.training import setup_config
from mjx_setup.training import setup_losses
from mjx_setup.training import setup_ppo
from mjx_setup.training import setup_rewards

OBS_SIZE = {"state": (51,), "pixels/depth": (48, 48, 1)}


def tiny_nets():
  setup = networks.make_ppo_networks(OBS_SIZE, 12, running_statistics.normalize,
                                     policy_hidden_layer_sizes=(16,), value_hidden_layer_sizes=(16,),
                                     switch_output=True)
  return setup_lib.Networks(setup, None)


def random_obs(key, batch):
  ks, kd = jax.random.split(key)
  return {"state": jax.random.normal(ks, batch + (51,)),
          "pixels/depth": jax.random.uniform(kd, batch + (48, 48, 1))}


@pytest.fixture(scope="module")
def walk_params():
  plain = networks.make_ppo_networks(OBS_SIZE, 12, running_statistics.normalize,
                                     policy_hidden_layer_sizes=(16,), value_hidden_layer_sizes=(16,))
  normalizer = running_statistics.init_state(
      {"state": jax.ShapeDtypeStruct(OBS_SIZE["state"], jnp.float32)})
  return plain, (normalizer, plain.policy_network.init(jax.random.PRNGKey(0)),
                 plain.value_network.init(jax.random.PRNGKey(1)))


def test_setup_policy_starts_as_the_walk_policy_and_does_not_switch(walk_params):
  plain, walk = walk_params
  nets = tiny_nets()
  cfg = setup_config.run_config("jump")
  normalizer, policy, _ = setup_lib.initial_params(cfg, nets, walk, jax.random.PRNGKey(2))
  obs = random_obs(jax.random.PRNGKey(3), (32,))
  dist = nets.setup.parametric_action_distribution
  walk_out = plain.policy_network.apply(walk[0], walk[1], obs)
  setup_out = nets.setup.policy_network.apply(normalizer, policy, obs)
  np.testing.assert_array_equal(np.asarray(dist.mode(setup_out[:, :-1])), np.asarray(dist.mode(walk_out)))
  # Deterministically it never switches; sampled, it switches with init_switch_prob per step.
  np.testing.assert_allclose(np.asarray(jax.nn.sigmoid(setup_out[:, -1])), cfg.init_switch_prob, rtol=1e-4)
  assert np.all(np.asarray(setup_out[:, -1]) < 0.0)   # its mean: tau_phi never fires
  cfg.init = "random"   # --no-init: other actions, the same switch output
  _, fresh, _ = setup_lib.initial_params(cfg, nets, walk, jax.random.PRNGKey(2))
  fresh_out = nets.setup.policy_network.apply(normalizer, fresh, obs)
  assert not np.allclose(np.asarray(fresh_out[:, :-1]), np.asarray(setup_out[:, :-1]))
  np.testing.assert_allclose(np.asarray(fresh_out[:, -1]), np.asarray(setup_out[:, -1]), rtol=1e-6)


def test_gait_control_adds_an_action_that_starts_at_the_walk_gait(walk_params):
  plain, walk = walk_params
  setup = networks.make_ppo_networks(OBS_SIZE, 13, running_statistics.normalize,
                                     policy_hidden_layer_sizes=(16,), value_hidden_layer_sizes=(16,),
                                     switch_output=True)
  nets = setup_lib.Networks(setup, None)
  cfg = setup_config.run_config("jump")
  cfg.gait_control = True
  normalizer, policy, _ = setup_lib.initial_params(cfg, nets, walk, jax.random.PRNGKey(2))
  obs = random_obs(jax.random.PRNGKey(3), (32,))
  dist = setup.parametric_action_distribution
  out = setup.policy_network.apply(normalizer, policy, obs)
  walk_mode = plain.parametric_action_distribution.mode(plain.policy_network.apply(walk[0], walk[1], obs))
  mode = dist.mode(out[:, :-1])
  np.testing.assert_array_equal(np.asarray(mode[:, :12]), np.asarray(walk_mode))
  np.testing.assert_array_equal(np.asarray(mode[:, 12]), 0.0)    # g = 1: the walk gait
  np.testing.assert_allclose(np.asarray(jax.nn.sigmoid(out[:, -1])), cfg.init_switch_prob, rtol=1e-4)
  # Sampled, the gait action explores with std 0.3 (before the tanh).
  scale = jax.nn.softplus(out[:, 25]) + networks.MIN_STD
  np.testing.assert_allclose(np.asarray(scale), 0.3, rtol=1e-5)
  # The frozen walk (and target) policies get the same columns, so the three roles stack.
  frozen = (walk[0], setup_lib.frozen_outputs(cfg, walk[1]))
  stacked = controller.stack(frozen, (normalizer, policy), frozen)
  outputs = controller.role_outputs(setup.policy_network.apply, stacked, obs)
  np.testing.assert_array_equal(np.asarray(dist.mode(outputs[controller.DEFAULT, :, :-1])), np.asarray(mode))


def initial_setup_policy(walk_params):
  """Tiny setup networks, their initial (normalizer, policy params) from the walk policy, and a
  batch of 32 observations."""
  nets = tiny_nets()
  normalizer, policy, _ = setup_lib.initial_params(setup_config.run_config("jump"), nets,
                                                   walk_params[1], jax.random.PRNGKey(2))
  return nets, normalizer, policy, random_obs(jax.random.PRNGKey(3), (32,))


def test_reset_switch_prob_keeps_the_torques_and_sets_a_constant_switch_probability(walk_params):
  nets, normalizer, policy, obs = initial_setup_policy(walk_params)
  # A trained switch output depends on the state; the reset removes that.
  layer = networks.output_layer(policy)
  trained = networks.with_output_layer(policy, layer["kernel"].at[:, -1].set(1.0), layer["bias"])
  apply = lambda params: nets.setup.policy_network.apply(normalizer, params, obs)
  assert np.ptp(np.asarray(apply(trained)[:, -1])) > 0.1
  reset = setup_lib.with_switch_prob(trained, 0.03)
  np.testing.assert_array_equal(np.asarray(apply(reset)[:, :-1]), np.asarray(apply(trained)[:, :-1]))
  np.testing.assert_allclose(np.asarray(jax.nn.sigmoid(apply(reset)[:, -1])), 0.03, rtol=1e-4)
  with pytest.raises(ValueError, match="0.7"):
    setup_lib.with_switch_prob(trained, 0.7)


def test_reset_action_std_sets_the_torques_noise_and_keeps_their_mean_and_the_switch(walk_params):
  nets, normalizer, policy, obs = initial_setup_policy(walk_params)
  # Every output state-dependent, as after training; the reset fixes the torques' scale alone.
  layer = networks.output_layer(policy)
  trained = networks.with_output_layer(policy, layer["kernel"] + 0.5, layer["bias"])
  apply = lambda params: np.asarray(nets.setup.policy_network.apply(normalizer, params, obs))
  before, after = apply(trained), apply(training_ppo.with_action_std(trained, 0.1, trailing_outputs=1))
  torques = (before.shape[-1] - 1) // 2
  np.testing.assert_array_equal(after[:, :torques], before[:, :torques])   # the means
  np.testing.assert_array_equal(after[:, -1], before[:, -1])               # the switch logit
  assert np.ptp(before[:, torques:-1]) > 0.1
  np.testing.assert_allclose(np.asarray(jax.nn.softplus(after[:, torques:-1])) + 0.001, 0.1, rtol=1e-5)


def shipped_setup_config(terrain):
  return json.loads((POLICIES / f"setup_{terrain}" / "config.json").read_text())


def test_the_default_config_is_the_shipped_runs_setting():
  # `train.py setup --terrain jump` repeats the shipped run; its config continued at a lower
  # learning rate, for more env steps and, in its last stage, with the start distance read from
  # the feet. It trained against the target as it was then (frozen/), a new run against the
  # shipped target (latest/), and it ran before runs had a wall-clock budget (0: none); it differs
  # in nothing else.
  shipped = shipped_setup_config("jump")
  default = json.loads(setup_config.run_config("jump").to_json())
  for key in ("learning_rate", "num_timesteps"):
    del shipped["ppo"][key], default["ppo"][key]
  assert (shipped.pop("start_x_from"), default.pop("start_x_from")) == ("feet", "base")
  assert "wall_clock_budget_s" not in shipped and default.pop("wall_clock_budget_s") == 0.0   # none then
  assert (shipped.pop("target_checkpoint"), default.pop("target_checkpoint")) == (
      "assets/policies/target_jump/frozen", "assets/policies/target_jump/latest")
  assert shipped == default
  for path in (shipped["walk_checkpoint"], "assets/policies/target_jump/frozen"):
    assert (REPO / path / "manifest.json").is_file(), path


def test_a_walking_targets_setup_run_is_the_jumps_with_a_budget():
  # The gaps, hurdles, stairs and stones setups train as the jump's (Algorithm 1, AWTV + extended
  # reward, against their shipped target) within 2 CPU-hours, evaluated less often.
  jump = json.loads(setup_config.run_config("jump").to_json())
  for key in ("terrain", "target_checkpoint", "success_criterion", "wall_clock_budget_s"):
    del jump[key]
  del jump["ppo"]["eval_every"]
  for name in ("gaps", "hurdles", "stairs", "stones"):
    cfg = json.loads(setup_config.run_config(name).to_json())
    assert (cfg.pop("wall_clock_budget_s"), cfg["ppo"].pop("eval_every")) == (7200.0, 150)
    assert (cfg.pop("terrain"), cfg.pop("target_checkpoint")) == (
        name, f"assets/policies/target_{name}/latest")
    assert cfg.pop("success_criterion") == 0.8   # no single-artifact figure in the paper
    assert cfg == jump, name
  # The shipped gaps, hurdles and stairs setups ran on this default (`train.py setup --terrain
  # gaps` repeats it), against the targets shipped today; the first hurdles and stairs setups,
  # kept as runs, trained against the first targets, kept beside them (frozen/).
  for name in ("gaps", "hurdles", "stairs"):
    shipped, default = shipped_setup_config(name), json.loads(setup_config.run_config(name).to_json())
    assert shipped == default, name
  for name in ("hurdles", "stairs"):
    first = json.loads((REPO / f"assets/runs/setup_{name}/config.json").read_text())
    assert first["target_checkpoint"] == f"assets/policies/target_{name}/frozen"
    assert (REPO / first["target_checkpoint"] / "manifest.json").is_file()


def test_each_reward_variant_is_the_papers_formula():
  scores = setup_rewards.StepScores(
      target_reward=jnp.array([1.0, 1.0, 1.0]), value=jnp.array([50.0, 50.0, 50.0]),
      next_value=jnp.array([49.0 / 0.99, 49.0 / 0.99 + 1 / 0.99, 0.0]),   # A_hat = 0, 1, -49
      setup_action=jnp.zeros((3, 12)), target_action=jnp.stack([jnp.zeros(12), jnp.full(12, 0.5),
                                                                jnp.ones(12)]))
  params = setup_rewards.default_params()
  got = {}
  for name in setup_rewards.REWARDS:
    params.name = name
    got[name] = np.asarray(setup_rewards.reward(scores, 0.99, params))
  np.testing.assert_allclose(got["original"], [1.0, 1.0, 1.0])
  np.testing.assert_allclose(got["constant"], [1.5, 1.5, 1.5])
  np.testing.assert_allclose(got["target_torque"], np.exp(-2.0 * np.array([0.0, 0.25, 1.0])), rtol=1e-6)
  np.testing.assert_allclose(got["target_value"], [0.5, 0.5, 0.5])
  # AWTV: the full target value where its TD error is 0, x0.85 at A_hat = 1, nothing at A_hat = -49.
  np.testing.assert_allclose(got["awtv"], [0.5, 0.5 * 0.85, 0.0], atol=1e-5)
  params.name = "progress"
  with pytest.raises(ValueError, match="'progress'"):
    setup_rewards.reward(scores, 0.99, params)


def algorithm_1(events, extended=True):
  """The setup policy's stored rewards per Algorithm 1 (as setup_rewards reads it), one env: events
  are (who acts, r_hat, the episode ends) with who in default / setup / switch (the setup policy's
  switching step) / target."""
  stored, after_switch = [], False
  for who, r_hat, end in events:
    if who in ("setup", "switch"):
      stored.append(r_hat)
      after_switch = who == "switch"
    elif after_switch and extended:
      stored[-1] += r_hat            # not the setup policy (target, or walk after tau_theta)
    if end:
      after_switch = False
  return stored


# Three envs over 10 steps; env 0's and env 1's switches are still pending at step 5, where an
# iteration ends; the target hands back to walk inside env 0's and env 1's episodes.
EVENTS = [
    [("default", .1, 0), ("setup", .2, 0), ("switch", .3, 0), ("target", .4, 0), ("target", .5, 0),
     ("default", .9, 1), ("default", .3, 0), ("setup", .6, 0), ("switch", .2, 0), ("target", .1, 0)],
    [("setup", .5, 0), ("setup", .5, 0), ("setup", .5, 0), ("switch", 1., 0), ("target", 2., 0),
     ("target", 3., 0), ("target", 4., 0), ("default", 5., 0), ("default", 9., 1), ("default", 9., 0)],
    [("setup", .3, 0), ("switch", .1, 0), ("target", -.2, 1), ("default", 9., 0), ("setup", .4, 0),
     ("setup", .4, 0), ("setup", .4, 0), ("setup", .4, 0), ("setup", .4, 0), ("setup", .4, 0)],
]


@pytest.mark.parametrize("extended", [True, False])
def test_extended_reward_bookkeeping_gives_algorithm_1s_sums(extended):
  who = np.array([[e[0] for e in env] for env in EVENTS]).T        # (T, B)
  r_hat = jnp.asarray(np.array([[e[1] for e in env] for env in EVENTS]).T, jnp.float32)
  end = jnp.asarray(np.array([[e[2] for e in env] for env in EVENTS]).T, bool)
  switched = jnp.asarray(who == "switch")
  kept = who == "setup"

  def step(carry, xs):
    total, waiting = carry
    total, waiting, completed = setup_rewards.extend(total, waiting, *xs, extended=extended)
    return (total, waiting), (total, completed)

  carry = (jnp.zeros(3), jnp.zeros(3, bool))
  outs = []
  for part in (slice(0, 5), slice(5, 10)):   # two iterations: the pending transition carries over
    carry, out = jax.lax.scan(step, carry, (switched[part], r_hat[part], end[part]))
    outs.append(out)
  totals = np.concatenate([np.asarray(o[0]) for o in outs])
  completed = np.concatenate([np.asarray(o[1]) for o in outs])
  for b in range(3):
    # Stored rewards in step order: kept-control steps in place, a switch where it completed.
    mine = sorted([(t, float(r_hat[t, b])) for t in range(10) if kept[t, b]]
                  + [(max(s for s in range(t + 1) if who[s, b] == "switch"), float(totals[t, b]))
                     for t in range(10) if completed[t, b]])
    np.testing.assert_allclose([r for _, r in mine], algorithm_1(EVENTS[b], extended)[:len(mine)],
                               rtol=1e-6)
  # Env 1's switch at step 3 completed at step 8, in the second iteration, with 1 + 2 + 3 + 4 + 5 + 9:
  # the walk policy's steps after the hand-back count.
  assert completed[8, 1] and totals[8, 1] == pytest.approx(24.0 if extended else 1.0)
  assert completed[5, 0] and totals[5, 0] == pytest.approx(2.1 if extended else 0.3)
  assert not completed[:, 2][3:].any() and bool(np.asarray(carry[1])[2]) is False


def hand_made_batch(key):
  """Env 0: walk, walk, setup, setup, its switching step, target (completing the switch); env 1:
  setup throughout."""
  n, t = 2, 6
  k_obs, k_raw, k_last, k_switch = jax.random.split(key, 4)
  mask = np.array([[0, 0, 1, 1, 0, 0], [1] * 6], np.float32)
  switch_mask = np.zeros((n, t), np.float32)
  switch_mask[0, 5] = 1.0
  obs = random_obs(k_obs, (n, t))
  return setup_losses.Batch(
      obs=obs, raw_action=jax.random.normal(k_raw, (n, t, 12)), log_prob=jnp.full((n, t), -10.0),
      reward=jnp.linspace(0.1, 1.2, n * t).reshape(n, t), termination=jnp.zeros((n, t)),
      truncation=jnp.asarray(1.0 - mask), mask=jnp.asarray(mask), last_obs=random_obs(k_last, (n,)),
      switch_obs=jax.tree.map(lambda x: x.at[0, 5].set(x[0, 4]), obs),
      switch_log_prob=jnp.full((n, t), -4.6), switch_reward=jnp.full((n, t), 3.0),
      switch_mask=jnp.asarray(switch_mask))


def test_masked_loss_ignores_steps_the_setup_policy_did_not_decide(walk_params):
  _, walk = walk_params
  nets = tiny_nets()
  cfg = setup_config.run_config("jump")
  normalizer, policy, value = setup_lib.initial_params(cfg, nets, walk, jax.random.PRNGKey(4))
  params = brax_losses.PPONetworkParams(policy=policy, value=value)
  grad = jax.jit(jax.grad(lambda p, b: setup_losses.loss(p, normalizer, b, jax.random.PRNGKey(5),
                                                      nets.setup, cfg, 0.99)[0]))
  batch = hand_made_batch(jax.random.PRNGKey(6))
  base = grad(params, batch)

  def changed(batch, env, steps):
    noise = lambda x: x.at[env, steps].set(x[env, steps] * 3.0 + 1.0)
    return batch._replace(obs=jax.tree.map(noise, batch.obs), raw_action=noise(batch.raw_action),
                          reward=noise(batch.reward), log_prob=noise(batch.log_prob))

  walk_and_target = np.array([0, 1, 5])      # env 0's steps taken by the walk and target policies
  same = grad(params, changed(batch, 0, walk_and_target))
  for a, b in zip(jax.tree.leaves(base), jax.tree.leaves(same)):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-9)
  other = grad(params, changed(batch, 1, np.array([2])))   # a setup step does count
  assert any(not np.allclose(np.asarray(a), np.asarray(b))
             for a, b in zip(jax.tree.leaves(base), jax.tree.leaves(other)))
  # So does the switching transition, through its reward.
  switched = grad(params, batch._replace(switch_reward=batch.switch_reward * 2.0))
  assert any(not np.allclose(np.asarray(a), np.asarray(b))
             for a, b in zip(jax.tree.leaves(base), jax.tree.leaves(switched)))


# -- end to end on tiny untrained walk and target policies ------------------------------------


def tiny_policy_checkpoint(path, kind):
  cfg = training_config.run_config(kind, None if kind == "walk" else "jump")
  cfg.env.depth = "off"
  cfg.ppo.policy_hidden, cfg.ppo.value_hidden = (16,), (16,)
  checkpoints.save(path, saved.initial_params(cfg),
                   dict(config=cfg.to_dict(), env_steps=0, wall_clock_s=0.0, git_revision="test"))
  return path


def tiny_setup_config(tmp):
  cfg = setup_config.run_config("jump")
  cfg.walk_checkpoint = str(tiny_policy_checkpoint(tmp / "walk", "walk"))
  cfg.target_checkpoint = str(tiny_policy_checkpoint(tmp / "target", "target"))
  p = cfg.ppo
  p.num_envs, p.unroll_length, p.num_minibatches, p.num_updates_per_batch = 4, 8, 2, 1
  p.num_timesteps, p.episode_length, p.eval_every = 64, 40, 1
  p.num_eval_envs, p.eval_horizon = 2, 16
  cfg.checkpoint_minutes = 0.0
  return cfg


def test_setup_training_runs_past_the_goal_and_evaluation_ends_there(tmp_path):
  from mjx_setup.policies import system
  cfg = tiny_setup_config(tmp_path)
  _, _, walk_cfg, target_cfg, _ = setup_lib.load_frozen(cfg)
  assert system.env_config(walk_cfg, target_cfg).end_on_success
  assert not setup_ppo.training_env_config(cfg, walk_cfg, target_cfg).end_on_success
  cfg.ppo.end_on_goal = True
  assert setup_ppo.training_env_config(cfg, walk_cfg, target_cfg).end_on_success
  # Stored starts are for training only; evaluation keeps the paper's start distribution.
  cfg.start_states, cfg.start_states_share = "a.npz,b.npz", 0.5
  trained_in = setup_ppo.training_env_config(cfg, walk_cfg, target_cfg)
  assert (trained_in.start_states, trained_in.start_states_share) == ("a.npz,b.npz", 0.5)
  assert setup_lib.system_env_config(cfg, walk_cfg, target_cfg).get("start_states_share", 0.0) == 0.0
  cfg.start_x_focus, cfg.start_x_focus_share = (0.0, 0.4), 0.3
  trained_in = setup_ppo.training_env_config(cfg, walk_cfg, target_cfg)
  assert (tuple(trained_in.start_x_focus), trained_in.start_x_focus_share) == ((0.0, 0.4), 0.3)
  assert setup_lib.system_env_config(cfg, walk_cfg, target_cfg).get("start_x_focus_share", 0.0) == 0.0
  # The gait action and what it scales reach both envs (training and evaluation act alike).
  cfg.gait_control, cfg.gait_scales = True, "swing_and_residual"
  for env_cfg in (setup_ppo.training_env_config(cfg, walk_cfg, target_cfg),
                  setup_lib.system_env_config(cfg, walk_cfg, target_cfg)):
    assert (env_cfg.gait_amplitude_action, env_cfg.gait_action_scales) == (True, "swing_and_residual")
  # So does the walk's heading hold after the hand-back (off by default, as the walk run's).
  assert not setup_lib.system_env_config(cfg, walk_cfg, target_cfg).heading_hold.stance
  cfg.heading_hold = (0.2, 0.1)
  for env_cfg in (setup_ppo.training_env_config(cfg, walk_cfg, target_cfg),
                  setup_lib.system_env_config(cfg, walk_cfg, target_cfg)):
    assert env_cfg.heading_hold.to_dict() == dict(stance=0.2, swing=0.1, lateral=0.0, from_handback=True,
                                                  roles="walk")
  cfg.heading_hold = (0.2, -0.1)
  with pytest.raises(ValueError, match=r"heading_hold .* got \(0.2, -0.1\)"):
    setup_config.check_config(cfg)
  cfg.heading_hold = (0.0, 0.0)
  # And what the start distance measures (the base's x, as the shipped run, unless set).
  assert setup_lib.system_env_config(cfg, walk_cfg, target_cfg).start_x_from == "base"
  cfg.start_x_from = "feet"
  for env_cfg in (setup_ppo.training_env_config(cfg, walk_cfg, target_cfg),
                  setup_lib.system_env_config(cfg, walk_cfg, target_cfg)):
    assert env_cfg.start_x_from == "feet"
  assert setup_lib.system_env_config(cfg, walk_cfg, target_cfg, start_x_from="base").start_x_from == "base"
  cfg.start_x_from = "toes"
  with pytest.raises(ValueError, match="start_x_from must be one of .* got 'toes'"):
    setup_config.check_config(cfg)
  cfg.start_x_from = "base"
  cfg.gait_scales = "stride"
  with pytest.raises(ValueError, match="'stride'"):
    setup_config.check_config(cfg)
  cfg.gait_control, cfg.gait_scales = False, "swing_and_residual"
  with pytest.raises(ValueError, match="needs gait_control"):
    setup_config.check_config(cfg)
  cfg.gait_scales = "swing"
  cfg.reward.extend_until = "never"
  with pytest.raises(ValueError, match="'never'"):
    setup_config.check_config(cfg)


@pytest.fixture(scope="module")
def setup_run(tmp_path_factory):
  tmp = tmp_path_factory.mktemp("setup")
  cfg = tiny_setup_config(tmp)
  out = tmp / "setup_jump"
  setup_ppo.train(cfg, out, progress=False)
  first = checkpoints.read_manifest(out / "latest")
  cfg.ppo.num_timesteps = 96
  with pytest.raises(ValueError, match="--resume"):
    setup_ppo.train(cfg, tmp / "fresh", reset_switch_prob=0.05, progress=False)
  with pytest.raises(ValueError, match="reset_action_std applies to a resumed run"):
    setup_ppo.train(cfg, tmp / "fresh", reset_action_std=0.1, progress=False)
  # The resume is also the budget's test: two iterations of 32 planned, a wall-clock budget the
  # first (it compiles) spends (each setup run compiles its iteration anew).
  cfg.ppo.num_timesteps = 128
  cfg.wall_clock_budget_s = first["wall_clock_s"] + 0.5
  setup_ppo.train(cfg, out, resume=True, progress=False, reset_switch_prob=0.05, reset_action_std=0.1)
  return cfg, out, first, tmp


def test_setup_run_logs_checkpoints_and_resumes(setup_run):
  import csv
  cfg, out, first, _ = setup_run
  assert first["env_steps"] == 64 and first["config"]["kind"] == "setup"
  assert first["frozen_policies"]["walk"]["checkpoint"] == cfg.walk_checkpoint
  assert first["gamma"] == pytest.approx(0.99)
  resumed = checkpoints.read_manifest(out / "latest")
  assert resumed["env_steps"] == 96 and resumed["wall_clock_s"] >= first["wall_clock_s"]
  with (out / "metrics.csv").open() as f:
    evals = list(csv.DictReader(f))
  assert [int(r["step"]) for r in evals] == [0, 32, 64, 96]
  # best/ holds the params of the best evaluation over the run and its resume.
  best = checkpoints.read_manifest(out / "best")["metrics"]["eval/episode_success"]
  assert best == pytest.approx(max(float(r["eval/episode_success"]) for r in evals))
  with (out / "training.csv").open() as f:
    rows = list(csv.DictReader(f))
  assert [int(r["step"]) for r in rows] == [32, 64, 96]
  # An iteration may hold no setup decision (every env past its switch); the run as a whole does.
  shares = [float(r["episode/setup_share"]) for r in rows]
  assert all(0.0 <= x <= 1.0 for x in shares) and max(shares) > 0.0
  assert all(np.isfinite(float(r["training/v_loss"])) for r in rows)
  assert (out / "best" / "manifest.json").exists() and (out / "learning_curve.png").exists()


def test_a_setup_run_stops_before_an_iteration_past_its_budget(setup_run):
  cfg, out, _, _ = setup_run
  after = checkpoints.read_manifest(out / "latest")
  assert after["env_steps"] == 96 < cfg.ppo.num_timesteps == 128   # one of the two iterations
  with pytest.raises(ValueError, match="wall_clock_budget_s"):
    setup_ppo.train(cfg, out, resume=True, progress=False)


def test_eval_single_writes_the_papers_table(setup_run, capsys):
  import eval as eval_cli
  _, out, _, tmp = setup_run
  assert eval_cli.main(["single", "--terrain", "jump", "--checkpoint", str(out / "latest"),
                        "--episodes", "2", "--horizon", "16", "--out", str(tmp / "results"),
                        "--sampled-roles", "walk,setup", "--json", "--heading-hold", "0.2", "0.1",
                        "--start-x-from", "feet",
                        "--save-states", str(tmp / "states.npz"), "--save-states-every", "1"]) == 0
  report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
  # The setup policy's states, relative to the block: before it, standing height above the ground.
  states = start_states.load(tmp / "states.npz", 19, 18)
  assert len(states.qpos) >= 1
  assert float(states.qpos[:, 0].max()) < 0.0 and -2.3 < float(states.qpos[:, 0].min())
  assert 0.7 < float(states.qpos[:, 2].min()) and float(states.qpos[:, 2].max()) < 1.3
  assert report["sampled_roles"] == ["default", "setup"]   # (test_system covers the mean actions)
  assert report["env_steps"] == 96
  assert report["heading_hold"] == dict(stance=0.2, swing=0.1, lateral=0.0, from_handback=True, roles="walk")
  assert report["start_x_from"] == "feet"
  table = (tmp / "results" / "single_jump.md").read_text()
  assert "No Setup Policy" in table and "82.2" in table and "1.5" in table
  assert "successes / runs by start" in table
  written = json.loads((tmp / "results" / "single_jump.json").read_text())
  assert written["settings"]["heading_hold"] == report["heading_hold"]
  assert written["settings"]["start_x_from"] == "feet"
  # Measured from the feet, the bases start 0.26-2.47 m before the block (toes 0.18-0.22 m ahead
  # of the base, plus the one-cell foot of the block's face).
  starts = {row: [r["start"] for r in written["runs"][row]] for row in ("setup", "no_setup")}
  assert starts["setup"] == starts["no_setup"] and all(0.26 <= s <= 2.47 for s in starts["setup"])
  # Each row's summary is its runs' records: successes, switches, and the successes by start.
  for row in ("setup", "no_setup"):
    records = written["runs"][row]
    assert report[row]["success"] == pytest.approx(100.0 * np.mean([r["success"] for r in records]))
    assert report[row]["switched"] == pytest.approx(
        100.0 * np.mean([r["switch_x"] is not None for r in records]))
    assert sum(b["succeeded"] for b in written["by_start"][row]) == sum(r["success"] for r in records)
  # 16 steps (0.27 s) from the paper's starts (|y| <= 0.6 m): each run ends beside its start (a
  # fall may twist it, so its heading is only checked to be an angle).
  for run in written["runs"]["setup"]:
    assert abs(run["end_y"]) < 0.9 and abs(run["end_yaw"]) <= np.pi
    assert abs(run["end_x"] + run["start"]) < 0.5   # end x from the block: near where it started
    assert (run["switch_speed"] is None) == (run["switch_x"] is None)
  assert (tmp / "results" / "single_jump.png").exists()
  with pytest.raises(ValueError, match="not a setup policy"):
    eval_cli.main(["single", "--terrain", "jump", "--checkpoint", str(tmp / "walk")])


def test_eval_export_writes_every_role_and_each_matches_jax(setup_run, capsys):
  import eval as eval_cli
  from mjx_setup.policies import export
  _, out, _, tmp = setup_run
  assert eval_cli.main(["export", "--checkpoint", str(out / "latest"), "--out", str(tmp / "exported"),
                        "--json"]) == 0
  report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
  assert report["roles"] == ["walk", "setup_jump", "target_jump"]
  system = json.loads((tmp / "exported" / export.SYSTEM).read_text())
  for name, role in system["roles"].items():
    assert max(report["check"][name].values()) < 1e-4, (name, report["check"][name])
    policy = export.NumpyPolicy(tmp / "exported" / role["files"]["npz"])
    assert (tmp / "exported" / role["files"]["onnx"]).stat().st_size > 1000
    logits = policy.switch_logit(np.zeros((2, 51)), np.ones((2, 48, 48, 1)))
    if role["role"] != "setup":   # the controller's constant "never switch"
      np.testing.assert_allclose(logits, controller.NEVER_SWITCH_LOGIT, atol=1e-4)
  assert system["roles"]["walk"]["checkpoint"] == str(tmp / "walk")
  assert system["action_law"]["actuation"]["mode"] == "pd_residual"
  assert "tau_theta" in system["rules"]["target -> walk"]


def test_a_setup_policy_is_served_only_with_the_target_it_was_trained_against(tmp_path):
  """The paper freezes the target: a setup policy's target checkpoint that has since been retrained
  in place (other env steps or revision than its manifest recorded) is a one-line error, not a
  silent new pairing; every shipped setup policy's target is still the one it was trained with."""
  target, setup = tmp_path / "target", tmp_path / "setup"
  for d in (target, setup):
    d.mkdir()
  (target / "manifest.json").write_text(json.dumps({"env_steps": 100, "git_revision": "abc"}))
  (setup / "manifest.json").write_text(json.dumps({
      "config": {"target_checkpoint": str(target)},
      "frozen_policies": {"target": {"checkpoint": str(target), "env_steps": 100, "git_revision": "abc"}}}))
  assert checkpoints.frozen_target(setup) == str(target)
  (target / "manifest.json").write_text(json.dumps({"env_steps": 200, "git_revision": "abc"}))
  with pytest.raises(checkpoints.CheckpointError, match="trained against .* at 100 env steps .* now holds 200"):
    checkpoints.frozen_target(setup)
  for shipped in sorted(POLICIES.glob("setup_*")):
    checkpoints.frozen_target(shipped / "best")


def test_successes_are_binned_by_start_distance():
  runs = {"setup": [dict(start=s, success=w) for s, w in
                    [(0.0, False), (0.34, True), (0.35, True), (1.49, False), (1.5, True), (2.2, True)]]}
  binned = results.by_start(runs, edges=(0.0, 0.35, 0.9, 1.5, 2.2))["setup"]
  assert [(b["runs"], b["succeeded"]) for b in binned] == [(2, 1), (1, 1), (1, 0), (2, 2)]
  assert "| Setup Policy | 1 / 2 | 1 / 1 | 0 / 1 | 2 / 2 |" in results.by_start_markdown({"setup": binned})
  assert len(results.by_start(runs)["setup"]) == len(results.START_BINS) - 1
  # Starts beyond the last edge (bases measured from the feet) fall in the last bin, which says so.
  runs["setup"].append(dict(start=2.4, success=False))
  last = results.by_start(runs, edges=(0.0, 0.35, 0.9, 1.5, 2.2))["setup"][-1]
  assert (last["to"], last["runs"], last["succeeded"]) == (2.4, 3, 2)


def load_script(name):
  """scripts/<name>.py as a module (scripts/ is not a package)."""
  import importlib.util
  path = REPO / "scripts" / f"{name}.py"
  spec = importlib.util.spec_from_file_location(name, path)
  module = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(module)
  return module


def test_probe_setup_reports_where_it_switched_and_what_awtv_paid(setup_run, capsys):
  _, out, _, _ = setup_run
  probe = load_script("probe_setup")
  # Standing starts 0.6-0.8 m out are detected at once, and a rule that fires at every setup step
  # then switches there at the first step: where the runs start.
  assert probe.main([str(out / "latest"), "--mode", "rule", "--episodes", "2", "--horizon", "12",
                     "--start-x", "0.6", "0.8", "--rule-min-setup-steps", "0", "--rule-far", "5",
                     "--rule-speed", "100", "--training-env"]) == 0
  report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
  assert report["switched"] == 100.0
  quartiles = report["switch_m_before_block"]   # of where the runs switched
  assert len(quartiles) == 3 and quartiles == sorted(quartiles)
  assert all(0.59 < d < 0.81 for d in report["switch_m_before_block"])
  assert report["success"] + report["fell"] <= 100.0   # a run that reached the goal did not fall
  # Every run switched, so the successful switches are the successful runs.
  assert report.get("extended_reward_succeeded", {"runs": 0})["runs"] == round(report["success"] / 50)
  extended = [report[k]["runs"] for k in ("extended_reward_succeeded", "extended_reward_failed")
              if k in report]
  assert sum(extended) == 2
  for window in report["awtv_by_setup_step"].values():
    assert np.isfinite(window["awtv"]) and window["abs_td"] >= 0.0
  with pytest.raises(ValueError, match="gait_control"):
    probe.main([str(out / "latest"), "--mode", "stand"])
  with pytest.raises(ValueError, match="not a setup policy"):
    probe.main([str(out.parent / "walk")])


def test_switch_distance_hands_over_where_the_detection_distance_says(setup_run, capsys):
  _, _, _, tmp = setup_run
  sweep = load_script("switch_distance")
  sweep.main(["--walk-checkpoint", str(tmp / "walk"), "--target-checkpoint", str(tmp / "target"),
              "--distances", "5", "0.01", "--episodes", "2", "--horizon", "12",
              "--out", str(tmp / "sweep"), "--json"])
  rows = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
  # Every start (0-2.2 m out) is within 5 m: all hand over at once, where they start. Neither of
  # these two runs comes within 0.01 m of the block in 12 steps: never detected, never switched.
  assert rows["5.0"]["switched"] == 100.0 and -2.21 < rows["5.0"]["mean_switch_x"] < 0.0
  assert rows["0.01"]["switched"] == 0.0 and rows["0.01"]["mean_switch_x"] is None
  assert "| 5.0 |" in (tmp / "sweep" / "switch_distance_jump.md").read_text()
  with pytest.raises(ValueError, match=r"--distances must be > 0 m, got \[0.0\]"):
    sweep.main(["--distances", "1.0", "0"])
