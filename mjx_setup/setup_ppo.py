"""Setup-policy training (the paper's Algorithm 1) from Brax's PPO pieces, one iteration under jit.

One iteration (`make_iteration`, PureJaxRL style):
  1. N envs of the switching system (system.py) run `unroll_length` control steps. Every step each
     role's network sees the batch (controller.role_outputs); the setup policy samples its torques
     (Brax's tanh-Gaussian) and a switch bit b ~ Bernoulli(sigmoid(tau_phi)); the controller
     (system.switch_roles, the function evaluation uses too) picks each env's acting role; the walk
     and target policies act deterministically (frozen). Every step gets the setup reward
     (setup_rewards.py) from the target's reward and value function.
  2. The setup policy's transitions are the steps where it decided: it kept control (b = 0: its
     torques acted; stored in place) or it switched (b = 1: the target's torques acted, so b alone
     is its action). A switching transition is held back, carried across iterations, until its
     extended reward is whole (`setup_rewards.extend`: at the episode's end, by default), then
     enters that iteration's batch as a terminal one-step transition: the paper's "clear all but
     the last entry". Every other step is masked out of the loss.
  3. PPO update (`loss`): Brax's GAE over the in-place steps, where a step the setup policy did not
     decide is a GAE cut (the step before a switch bootstraps on the setup value there); Brax's
     clipped surrogate, value loss and entropy bonus, each a mean over the setup policy's
     transitions only; Brax's gradient update with optax Adam. The setup policy's observation
     normalizer (started from the walk policy's) is updated on the states where it decided.

A training episode ends at a fall (or the goal, with `end_on_goal`), after `episode_length` steps,
and, with `extend_until` "handback", where the target hands back to walk (`system.target_done`:
tau_theta once the jump motion has run its course); the env then restarts from a start drawn this
iteration from the paper's start distribution (walk acts until the oracle detects the block), or
a `start_states_share` of them from stored snapshots (run config `start_states`).
"""
from __future__ import annotations

import functools
import math
import pathlib
import time
from typing import Any, NamedTuple, Optional

import jax
import jax.numpy as jnp
import ml_collections
import optax
from brax.training import gradients
from brax.training.acme import running_statistics
from brax.training.agents.ppo import losses as brax_losses

from mjx_setup import checkpoints
from mjx_setup import paths
from mjx_setup import controller
from mjx_setup import env as env_lib
from mjx_setup import networks
from mjx_setup import setup_rewards
from mjx_setup import system
from mjx_setup import training



def run_config(terrain: str = "jump") -> ml_collections.ConfigDict:
  """The setup policy's run config on `terrain` (paper defaults where the paper gives them)."""
  if terrain not in training.TARGET_TERRAINS:
    raise ValueError(f"no target policy for terrain {terrain!r}; target terrains: "
                     f"{training.TARGET_TERRAINS}")
  return ml_collections.ConfigDict(dict(
      kind="setup", terrain=terrain,
      walk_checkpoint=str(paths.shipped_path("walk")),
      # The shipped target (for the jump: fine-tuned from perturbed stances and the setup policy's
      # own states; its first stage succeeded only from about its own start pose).
      target_checkpoint=str(paths.shipped_path("target", terrain)),
      init="walk",                # "walk": the walk policy's params (paper); "random" (--no-init)
      # Switch probability per step at initialisation (the switch logit's bias). The walk policy
      # never switches (deterministic: logit < 0), but PPO must be able to try switching. At 2% a
      # step (the shipped run) the sampled switches come all along the approach, and the robust
      # target succeeds from walking in 41-44% of runs switched 0.85-1.0 m out
      # (scripts/switch_distance.py), so PPO learns where to switch. At 40% the system starts as
      # "No Setup" (a switch within ~2 steps of detection); with the first target, runs at 1% and
      # 5% learned never to switch (docs/history.md, "Setup policy").
      init_switch_prob=0.02,
      # One more action that scales the walk gait's swing (env `gait_amplitude_action`; at
      # initialisation the gait is unchanged). Off, the setup policy can only step in place.
      gait_control=False,
      # What it scales (env `gait_action_scales`): "swing", or "swing_and_residual", which blends
      # the walk policy's motion (g = 1) with a PD hold of the stance (g = 0).
      gait_scales="swing",
      # Training only: a share of the training episodes starts from stored snapshots (env
      # `start_states`), e.g. the setup policy's own stances moved to where the target succeeds
      # from them (start_states.relocated), so it meets those states without first finding them.
      # Evaluation always starts from the paper's distribution.
      start_states="",            # .npz path(s), comma-separated; "" for none
      start_states_share=0.0,     # in [0, 1]
      # Training only: a share of the starts drawn from (near, far) m before the artifact instead
      # of the paper's 0-2.2 m (env `start_x_focus`), e.g. the near starts (within 0.35 m) that
      # the shipped run at 30.00M won in 1 of 43 evaluation runs, where No Setup won 2 (a 0.3
      # share at 0-0.4 m for 7M env steps did not change that: docs/history.md, "Setup policy").
      start_x_focus=(0.0, 0.0),
      start_x_focus_share=0.0,    # in [0, 1]
      # (stance, swing) gains of the walk's heading hold once the target has handed back (env
      # `heading_hold`, actuation.heading_held; not in the paper, whose walk has no heading
      # input); (0, 0): off, the walk policy as it is.
      heading_hold=(0.0, 0.0),
      # What the start distance measures, training and the evaluations in it (env
      # `start_x_from`): "base" (the shipped run to 30.00M env steps) or "feet" (no start with the
      # toes over the block; the shipped run's last stage, from 30.00M).
      start_x_from="base",
      reward=setup_rewards.default_params(),
      ppo=ml_collections.ConfigDict(dict(
          num_timesteps=16_000_000,   # env steps (all roles); the shipped run went on to 30.00M
          num_envs=128,
          unroll_length=40,
          num_minibatches=4,
          num_updates_per_batch=4,
          learning_rate=1e-4,         # the shipped run: 3e-5 from 15.33M, 2e-5 from 22.70M
          entropy_cost=1e-3,
          gae_lambda=0.95,            # Baselines default (gamma is the target's discount)
          clipping_epsilon=0.2,
          max_grad_norm=0.5,         # (the networks are the walk policy's: its checkpoint says)
          # 1000 control steps, 16.7 s: walk up to 0.7 m to detection, set up, jump (1.6 s), land and
          # walk 3 m to the goal (~190 steps from the target's own start: runs/probes).
          episode_length=1000,
          # The goal does not end a training episode (walk walks on to the time limit or the
          # field's end, 8.7 m past the block): ended there, a switch that reached it would earn
          # less AWTV than one after which the target dithers and falls (docs/history.md, "Setup policy").
          end_on_goal=False,
          eval_every=50,              # iterations between system evaluations (the mean, but
                                      # for eval_sampled_roles)
          num_eval_envs=64,
          eval_horizon=1200,          # the system's goal is past the block: as eval.py
          # Roles that sample in evaluations, e.g. ("walk", "setup"); "switch": the setup policy's
          # switch bit alone (system.SWITCH). The learned switch is a per-step hazard below 1/2,
          # which under the mean never fires, so the evaluations sample the setup policy.
          eval_sampled_roles=("setup",),
          seed=0,
      )),
      checkpoint_minutes=5.0,
      success_criterion=0.822,       # the paper's Setup Policy success on the jump
  ))


def check_config(cfg) -> None:
  setup_rewards.check(cfg.reward)
  if cfg.init not in ("walk", "random"):
    raise ValueError(f"init must be 'walk' or 'random', got {cfg.init!r}")
  check_switch_prob(cfg.init_switch_prob, "init_switch_prob")
  env_lib.check_gait_action_scales(cfg.get("gait_scales", "swing"), "gait_scales")
  if cfg.get("gait_scales", "swing") != "swing" and not cfg.get("gait_control", False):
    raise ValueError(f"gait_scales={cfg.gait_scales!r} scales the gait action: it needs gait_control")
  hold = tuple(cfg.get("heading_hold", (0.0, 0.0)))
  if len(hold) != 2 or not min(hold) >= 0.0:
    raise ValueError(f"heading_hold must be (stance, swing) gains >= 0, got {hold}")
  env_lib.check_start_x_from(cfg.get("start_x_from", "base"), "start_x_from")
  p = cfg.ppo
  system.role_indices(p.eval_sampled_roles)
  if p.num_envs % p.num_minibatches:
    raise ValueError(f"num_envs={p.num_envs} must be a multiple of num_minibatches={p.num_minibatches}")


class Pending(NamedTuple):
  """Per env: the setup policy's switching transition while its reward is still being extended."""
  obs: Any              # the state where it switched
  log_prob: jax.Array   # behaviour log-probability of switching there
  reward: jax.Array     # its reward so far
  waiting: jax.Array    # bool


class Frozen(NamedTuple):
  """The frozen parts: walk and target policies (switch column padded) and the target's value."""
  walk: Any             # (normalizer, policy params)
  target: Any           # (normalizer, policy params)
  target_value: Any     # (normalizer, value params)


class TrainState(NamedTuple):
  normalizer: Any
  params: brax_losses.PPONetworkParams
  opt_state: Any
  env_state: Any
  pending: Pending
  steps: jax.Array      # (N,) control steps into each env's episode


class Batch(NamedTuple):
  """An iteration's setup-policy data, env-major ([N, T, ...]) for Brax-style minibatches."""
  obs: Any                 # in place: the state of every step
  raw_action: jax.Array    # (N, T, 12) pre-tanh torques sampled there
  log_prob: jax.Array      # behaviour log-probability of (b = 0, torques)
  reward: jax.Array
  termination: jax.Array   # fall or goal at this step
  truncation: jax.Array    # GAE cut: not a setup step, or the time limit
  mask: jax.Array          # a setup transition that kept control
  last_obs: Any            # (N, ...) the state after the last step (GAE bootstrap)
  switch_obs: Any          # held-back switching transitions completed at this step
  switch_log_prob: jax.Array
  switch_reward: jax.Array
  switch_mask: jax.Array


class Networks(NamedTuple):
  setup: Any               # PPONetworks with the switch output (all stacked roles share it)
  target_value_apply: Any  # the target's value network apply


def check_switch_prob(prob: float, name: str) -> None:
  """A switch output's constant probability per step must be in (0, 0.5): at 0 PPO could never
  sample a switch, and from 0.5 the deterministic policy would switch at once."""
  if not 0.0 < prob < 0.5:
    raise ValueError(f"{name} must be in (0, 0.5), got {prob}")


def switch_logit(prob: float) -> float:
  return math.log(prob) - math.log1p(-prob)


def with_switch_prob(policy_params, prob: float):
  """Setup-policy params whose switch output is a constant `prob` per step in every state (its
  kernel column zeroed, its bias the logit of `prob`); the torque outputs are untouched. Used on a
  resumed run (`reset_switch_prob`): a policy trained while it (almost) never switched, such as one
  that learned where to stand, then explores switching from where it now goes."""
  check_switch_prob(prob, "reset_switch_prob")
  layer = networks.output_layer(policy_params)
  return networks.with_output_layer(policy_params, layer["kernel"].at[:, -1].set(0.0),
                                    layer["bias"].at[-1].set(switch_logit(prob)))


def _masked_mean(x, mask):
  return jnp.sum(x * mask) / jnp.maximum(jnp.sum(mask), 1.0)


def log_prob(dist, outputs, raw_action, switch):
  """log pi(b, torques | s) of the setup policy: log P(b) plus, where it kept control (b = 0), the
  tanh-Gaussian log-density of its torques (where it switched the target's torques acted)."""
  logit = outputs[..., -1]
  keep = jax.nn.log_sigmoid(-logit) + dist.log_prob(outputs[..., :-1], raw_action)
  return jnp.where(switch > 0, jax.nn.log_sigmoid(logit), keep)


def loss(params: brax_losses.PPONetworkParams, normalizer, batch: Batch, key, nets, cfg, gamma):
  """Brax's PPO loss (compute_ppo_loss's terms) over the setup policy's transitions only."""
  p = cfg.ppo
  dist = nets.parametric_action_distribution
  policy = functools.partial(nets.policy_network.apply, normalizer, params.policy)
  value = functools.partial(nets.value_network.apply, normalizer, params.value)
  time_major = lambda x: jnp.swapaxes(x, 0, 1)

  outputs = policy(batch.obs)                                          # (N, T, 25)
  baseline = value(batch.obs)                                          # (N, T)
  vs, advantages = brax_losses.compute_gae(
      truncation=time_major(batch.truncation), termination=time_major(batch.termination),
      rewards=time_major(batch.reward), values=time_major(baseline),
      bootstrap_value=value(batch.last_obs), lambda_=p.gae_lambda, discount=gamma)
  vs, advantages = time_major(vs), time_major(advantages)
  new_log_prob = log_prob(dist, outputs, batch.raw_action, jnp.zeros_like(batch.reward))

  # Completed switching transitions are terminal: their return is their (extended) reward.
  switch_outputs = policy(batch.switch_obs)
  switch_baseline = value(batch.switch_obs)
  switch_log_prob = jax.nn.log_sigmoid(switch_outputs[..., -1])

  cat = lambda a, b: jnp.concatenate([a, b], axis=1)
  mask = cat(batch.mask, batch.switch_mask)
  adv = cat(advantages, batch.switch_reward - jax.lax.stop_gradient(switch_baseline))
  target = cat(vs, batch.switch_reward)
  values = cat(baseline, switch_baseline)
  # Steps that are masked out get ratio 1 (not exp of whatever their stale log-probabilities give).
  ratio = jnp.exp(jnp.where(mask > 0, cat(new_log_prob, switch_log_prob)
                            - cat(batch.log_prob, batch.switch_log_prob), 0.0))
  mean = _masked_mean(adv, mask)
  adv = (adv - mean) / (jnp.sqrt(_masked_mean(jnp.square(adv - mean), mask)) + 1e-8)
  surrogate = jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - p.clipping_epsilon,
                                                1 + p.clipping_epsilon) * adv)
  policy_loss = -_masked_mean(surrogate, mask)
  v_loss = 0.5 * 0.5 * _masked_mean(jnp.square(target - values), mask)   # Brax: 0.5 * vf_coef 0.5
  # Entropy: the switch bit's everywhere, the torques' where the setup policy kept control.
  logits = cat(outputs[..., -1], switch_outputs[..., -1])
  p_switch = jax.nn.sigmoid(logits)
  bernoulli = -(p_switch * jax.nn.log_sigmoid(logits) + (1 - p_switch) * jax.nn.log_sigmoid(-logits))
  torques = dist.entropy(outputs[..., :-1], key)
  entropy = _masked_mean(bernoulli, mask) + _masked_mean(torques, batch.mask)
  total = policy_loss + v_loss - p.entropy_cost * entropy
  return total, dict(policy_loss=policy_loss, v_loss=v_loss, entropy=entropy,
                     transitions=jnp.sum(mask), kl_approx=_masked_mean(-jnp.log(ratio), mask))


def system_env_config(cfg, walk_cfg, target_cfg, heading_hold=None,
                      start_x_from=None) -> ml_collections.ConfigDict:
  """The setup policy's system env: system.env_config with the walk's heading hold (`heading_hold`,
  else the run's), the run's `start_x_from` unless given, and its gait action if `gait_control`
  (scaling what `gait_scales` names)."""
  hold = heading_hold if heading_hold is not None else tuple(cfg.get("heading_hold", (0.0, 0.0)))
  env_cfg = system.env_config(walk_cfg, target_cfg, hold,
                              start_x_from or cfg.get("start_x_from", "base"))
  env_cfg.gait_amplitude_action = bool(cfg.get("gait_control", False))
  env_cfg.gait_action_scales = cfg.get("gait_scales", "swing")
  return env_cfg


def frozen_outputs(cfg, params, logit: float = controller.NEVER_SWITCH_LOGIT):
  """A walk or target policy's params padded to the setup policy's outputs: the gait action's
  (if `gait_control`) and the switch logit."""
  if cfg.get("gait_control", False):
    params = controller.with_gait_output(params)
  return controller.with_switch_output(params, logit)


def make_networks(system_env, walk_cfg, target_cfg) -> Networks:
  w = walk_cfg.ppo
  setup = networks.make_ppo_networks(
      system_env.observation_size, system_env.action_size, training._normalizer(walk_cfg),
      policy_hidden_layer_sizes=tuple(w.policy_hidden), value_hidden_layer_sizes=tuple(w.value_hidden),
      depth_pool=int(w.depth_pool), depth_features=int(w.depth_features), switch_output=True)
  target = training.network_factory(target_cfg.ppo)(
      system_env.observation_size, system_env.action_size,
      preprocess_observations_fn=training._normalizer(target_cfg))
  return Networks(setup, target.value_network.apply)


def initial_params(cfg, nets: Networks, walk_params, key):
  """(normalizer, policy, value) of an untrained setup policy: the walk policy's normalizer; the
  walk policy's params (or random ones) plus a switch output of bias `init_switch_prob` (and the
  gait action's, `gait_control`); a fresh value network."""
  walk_norm, walk_policy, _ = walk_params
  k_policy, k_value = jax.random.split(key)
  if cfg.init == "walk":
    policy = frozen_outputs(cfg, walk_policy, switch_logit(cfg.init_switch_prob))
  else:
    fresh = nets.setup.policy_network.init(k_policy)
    last = networks.output_layer(fresh)   # drop the switch column, then add it as for walk
    policy = controller.with_switch_output(
        networks.with_output_layer(fresh, last["kernel"][:, :-1], last["bias"][:-1]),
        switch_logit(cfg.init_switch_prob))
  return walk_norm, policy, nets.setup.value_network.init(k_value)


def load_frozen(cfg):
  """(Frozen, walk params, walk config, target config, their manifests) from the run config's
  walk and target checkpoints."""
  walk_params, walk_cfg, walk_manifest = training.load_params(cfg.walk_checkpoint)
  target_params, target_cfg, target_manifest = training.load_params(cfg.target_checkpoint)
  for path, got, want in ((cfg.walk_checkpoint, walk_cfg, "walk"),
                          (cfg.target_checkpoint, target_cfg, "target")):
    if got.get("kind", "walk") != want:
      raise ValueError(f"{path} holds a {got.get('kind', 'walk')} policy, not a {want} policy")
  if target_cfg.env.terrain != cfg.terrain:
    raise ValueError(f"{cfg.target_checkpoint} is a target policy for {target_cfg.env.terrain!r}, "
                     f"not {cfg.terrain!r}")
  frozen = Frozen(walk=(walk_params[0], frozen_outputs(cfg, walk_params[1])),
                  target=(target_params[0], frozen_outputs(cfg, target_params[1])),
                  target_value=(target_params[0], target_params[2]))
  return frozen, walk_params, walk_cfg, target_cfg, dict(walk=walk_manifest, target=target_manifest)


def make_iteration(system_env: env_lib.BipedEnv, nets: Networks, cfg, gamma: float):
  """`iteration(train_state, frozen, key) -> (train_state, metrics)`: one rollout and PPO update
  (see the module docstring), jitted."""
  p = cfg.ppo
  n, t = int(p.num_envs), int(p.unroll_length)
  wrapped = env_lib.BatchedDepthWrapper(env_lib.brax_training.VmapWrapper(system_env)) \
      if system_env.config.depth == "external" else env_lib.brax_training.VmapWrapper(system_env)
  dist = nets.setup.parametric_action_distribution
  policy_apply = nets.setup.policy_network.apply
  switch = system.switch_roles(system_env)
  target_done = system.target_done(system_env)
  until_handback = cfg.reward.extend_until == "handback"
  info_keys = tuple(system.initial_info(1))
  optimizer = optax.chain(optax.clip_by_global_norm(p.max_grad_norm), optax.adam(p.learning_rate))
  update = gradients.gradient_update_fn(
      functools.partial(loss, nets=nets.setup, cfg=cfg, gamma=gamma), optimizer,
      pmap_axis_name=None, has_aux=True)

  def control_step(policies: controller.Policies, frozen: Frozen, first, carry, key):
    state, pending, steps = carry
    outputs = controller.role_outputs(policy_apply, policies, state.obs)    # (3, N, 25)
    setup_out = outputs[controller.SETUP]
    k_torque, k_switch = jax.random.split(key)
    raw = dist.sample_no_postprocessing(setup_out[:, :-1], k_torque)
    b = jax.random.bernoulli(k_switch, jax.nn.sigmoid(setup_out[:, -1]))
    old_role = state.info["role"]
    state = switch(state, jnp.where(b, 1.0, -1.0))
    role = state.info["role"]
    switched = (role == controller.TARGET) & (old_role != controller.TARGET)
    kept = role == controller.SETUP
    setup_action = dist.postprocess(raw)
    frozen_action = dist.mode(controller.select(outputs, role)[:, :-1])
    nxt = wrapped.step(state, jnp.where(kept[:, None], setup_action, frozen_action))

    steps = steps + 1
    terminal = nxt.done > 0                                  # a fall (or the goal: end_on_goal)
    truncated = (steps >= p.episode_length) & ~terminal
    handed_back = (role == controller.TARGET) & target_done(nxt.pipeline_state, nxt.info["pair"])
    # The episode goes on under walk after the hand-back unless the extended reward stops there
    # (then nothing the setup policy did is left to score: the env restarts).
    end = terminal | truncated | (handed_back & until_handback)
    target_value = lambda obs: nets.target_value_apply(*frozen.target_value, obs)
    scores = setup_rewards.StepScores(
        target_reward=nxt.metrics["target_reward"], value=target_value(state.obs),
        next_value=jnp.where(terminal, 0.0, target_value(nxt.obs)), setup_action=setup_action,
        target_action=dist.mode(outputs[controller.TARGET, :, :-1]))
    reward = setup_rewards.reward(scores, gamma, cfg.reward)
    total, waiting, completed = setup_rewards.extend(pending.reward, pending.waiting, switched,
                                                     reward, end, bool(cfg.reward.extended))
    pick = lambda on, a, b: jnp.where(on.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)
    pending = Pending(obs=jax.tree.map(functools.partial(pick, switched), state.obs, pending.obs),
                      log_prob=jnp.where(switched, jax.nn.log_sigmoid(setup_out[:, -1]),
                                         pending.log_prob),
                      reward=total, waiting=waiting)
    out = dict(
        obs=state.obs, raw_action=raw,
        log_prob=log_prob(dist, setup_out, raw, jnp.zeros(n)), reward=reward,
        termination=terminal.astype(jnp.float32),
        truncation=(~kept | truncated).astype(jnp.float32),
        mask=(kept & ~truncated).astype(jnp.float32),
        switch_obs=pending.obs, switch_log_prob=pending.log_prob, switch_reward=total,
        # Whole at the episode's end, whatever ends it: like Baselines (the paper's PPO), the sum
        # counts a time limit as an end (a switch cut short there is rare in 1000 steps).
        switch_mask=completed.astype(jnp.float32),
        stats=dict(ended=end, handed_back=handed_back, goal=end & nxt.pipeline_state.succeeded,
                   fell=nxt.metrics["fell"] > 0, switched=switched,
                   decided=kept | switched, reward=reward,
                   switch_distance=jnp.where(switched, nxt.pipeline_state.terrain.artifact_start[:, 0]
                                             - state.pipeline_state.data.qpos[:, 0], 0.0)))
    # Restart ended envs from this iteration's starts (roles back to walk).
    restart = functools.partial(pick, end)
    nxt = nxt.replace(pipeline_state=jax.tree.map(restart, first.pipeline_state, nxt.pipeline_state),
                      obs=jax.tree.map(restart, first.obs, nxt.obs),
                      info={**nxt.info, **{k: restart(first.info[k], nxt.info[k]) for k in info_keys}})
    return (nxt, pending, jnp.where(end, 0, steps)), out

  def iteration(ts: TrainState, frozen: Frozen, key):
    k_starts, k_roll, k_update = jax.random.split(key, 3)
    first = wrapped.reset(jax.random.split(k_starts, n))
    first.info.update(system.initial_info(n))
    # The roles' params are fixed within the rollout: stacked once, outside the scan.
    policies = controller.stack(frozen.walk, (ts.normalizer, ts.params.policy), frozen.target)
    step = functools.partial(control_step, policies, frozen, first)
    (env_state, pending, steps), out = jax.lax.scan(
        step, (ts.env_state, ts.pending, ts.steps), jax.random.split(k_roll, t))
    stats = out.pop("stats")
    env_major = lambda x: jnp.swapaxes(x, 0, 1)
    batch = Batch(last_obs=env_state.obs, **jax.tree.map(env_major, out))
    normalizer = running_statistics.update(ts.normalizer, {"state": batch.obs["state"]},
                                           weights=batch.mask)
    normalizer = running_statistics.update(normalizer, {"state": batch.switch_obs["state"]},
                                           weights=batch.switch_mask)

    def sgd_epoch(carry, key):
      params, opt_state = carry
      k_perm, k_grad = jax.random.split(key)
      order = jax.random.permutation(k_perm, n)
      minibatches = jax.tree.map(
          lambda x: x[order].reshape((p.num_minibatches, n // p.num_minibatches) + x.shape[1:]), batch)

      def sgd_step(carry, mb_and_key):
        params, opt_state = carry
        mb, k = mb_and_key
        (_, metrics), params, opt_state = update(params, normalizer, mb, k, optimizer_state=opt_state)
        return (params, opt_state), metrics
      return jax.lax.scan(sgd_step, (params, opt_state),
                          (minibatches, jax.random.split(k_grad, p.num_minibatches)))

    (params, opt_state), loss_metrics = jax.lax.scan(
        sgd_epoch, (ts.params, ts.opt_state), jax.random.split(k_update, p.num_updates_per_batch))
    ended = jnp.sum(stats["ended"])
    metrics = {f"training/{k}": jnp.mean(v) for k, v in loss_metrics.items()}
    metrics.update({
        "episode/episodes": ended,
        "episode/success": jnp.sum(stats["goal"]) / jnp.maximum(ended, 1),
        "episode/handbacks": jnp.sum(stats["handed_back"]),
        "episode/fell": jnp.sum(stats["fell"] & stats["ended"]) / jnp.maximum(ended, 1),
        "episode/switches": jnp.sum(stats["switched"]),
        # nan (a gap in the curve) in an iteration without a switch
        "episode/switch_distance": jnp.sum(stats["switch_distance"]) / jnp.where(
            jnp.sum(stats["switched"]) > 0, jnp.sum(stats["switched"]), jnp.nan),
        "episode/setup_share": jnp.mean(stats["decided"]),
        "episode/setup_reward": jnp.sum(stats["reward"] * stats["decided"]) / jnp.maximum(
            jnp.sum(stats["decided"]), 1),
        "episode/setup_transitions": jnp.sum(batch.mask) + jnp.sum(batch.switch_mask)})
    return TrainState(normalizer, params, opt_state, env_state, pending, steps), metrics

  def init_state(setup_params, key):
    """The TrainState of (normalizer, policy, value) setup params: fresh envs and optimizer."""
    normalizer, policy, value = setup_params
    params = brax_losses.PPONetworkParams(policy=policy, value=value)
    state = wrapped.reset(jax.random.split(key, n))
    state.info.update(system.initial_info(n))
    pending = Pending(obs=state.obs, log_prob=jnp.zeros(n), reward=jnp.zeros(n),
                      waiting=jnp.zeros(n, bool))
    return TrainState(normalizer, params, optimizer.init(params), state, pending,
                      jnp.zeros(n, jnp.int32))

  return jax.jit(iteration), jax.jit(init_state)


def training_env_config(cfg, walk_cfg, target_cfg) -> ml_collections.ConfigDict:
  """The system env setup training runs in: evaluation's (system_env_config), but with the goal
  ending an episode only if `ppo.end_on_goal`, and the run's shares of starts from `start_states`
  and from `start_x_focus`."""
  env_cfg = system_env_config(cfg, walk_cfg, target_cfg)
  env_cfg.end_on_success = bool(cfg.ppo.end_on_goal)
  env_cfg.start_states = str(cfg.get("start_states", ""))
  env_cfg.start_states_share = float(cfg.get("start_states_share", 0.0))
  env_cfg.start_x_focus = tuple(float(b) for b in cfg.get("start_x_focus", (0.0, 0.0)))
  env_cfg.start_x_focus_share = float(cfg.get("start_x_focus_share", 0.0))
  return env_cfg


def env_steps_per_iteration(cfg) -> int:
  return int(cfg.ppo.num_envs) * int(cfg.ppo.unroll_length)


def train(cfg: ml_collections.ConfigDict, out, resume: bool = False, progress: bool = True,
          reset_switch_prob: Optional[float] = None, reset_action_std: Optional[float] = None):
  """Trains (or resumes) the setup policy run in `out`: CSV/TensorBoard logs, a progress bar,
  checkpoints (latest/ every `checkpoint_minutes`, best/ at the best evaluation) with the same
  resume behaviour as training.train (params and step count kept; optimizer state, PRNG stream and
  the held-back switching transitions start afresh). `reset_switch_prob` (resume only) sets the
  restored policy's switch output to that constant probability (with_switch_prob), and
  `reset_action_std` (resume only) its torques' exploration std (training.with_action_std; the
  switch output is untouched). Returns (setup params, last eval summary)."""
  check_config(cfg)
  for name, value in (("reset_switch_prob", reset_switch_prob), ("reset_action_std", reset_action_std)):
    if value is not None and not resume:
      raise ValueError(f"{name} applies to a resumed run (--resume)")
  out = pathlib.Path(out)
  latest, best = training.check_run_dir(out, resume), out / training.BEST
  frozen, walk_params, walk_cfg, target_cfg, sources = load_frozen(cfg)
  eval_env = env_lib.BipedEnv(system_env_config(cfg, walk_cfg, target_cfg))   # ends at the goal
  system_env = env_lib.BipedEnv(training_env_config(cfg, walk_cfg, target_cfg))
  nets = make_networks(system_env, walk_cfg, target_cfg)
  gamma = float(target_cfg.ppo.discounting)      # the paper: the target's discount
  like = initial_params(cfg, nets, walk_params, jax.random.PRNGKey(int(cfg.ppo.seed)))
  start_step, start_wall, params = 0, 0.0, like
  if resume:
    manifest = checkpoints.read_manifest(latest)
    start_step, start_wall = int(manifest["env_steps"]), float(manifest["wall_clock_s"])
    params = checkpoints.load(latest, like=like)
    if reset_switch_prob is not None:
      params = (params[0], with_switch_prob(params[1], reset_switch_prob), params[2])
    if reset_action_std is not None:
      params = (params[0], training.with_action_std(params[1], reset_action_std, trailing_outputs=1),
                params[2])
  if start_step >= int(cfg.ppo.num_timesteps):
    raise ValueError(f"{latest} already has {start_step} >= num_timesteps={cfg.ppo.num_timesteps} steps")
  out.mkdir(parents=True, exist_ok=True)
  if resume:
    for name in (training.EVAL_CSV, training.TRAINING_CSV):
      training.truncate_csv(out / name, start_step)
  (out / "config.json").write_text(cfg.to_json(indent=2))

  iteration, init_state = make_iteration(system_env, nets, cfg, gamma)
  evaluate_system = system.make_rollout(eval_env, nets.setup.policy_network.apply,
                                        nets.setup.parametric_action_distribution,
                                        int(cfg.ppo.num_eval_envs), int(cfg.ppo.eval_horizon),
                                        system.role_indices(cfg.ppo.eval_sampled_roles))
  per_iteration = env_steps_per_iteration(cfg)
  iterations = math.ceil((int(cfg.ppo.num_timesteps) - start_step) / per_iteration)
  logger = training.RunLogger(out, start_step + iterations * per_iteration, start_step,
                              show_bar=progress)
  revision = checkpoints.git_revision()
  key = jax.random.PRNGKey(int(cfg.ppo.seed) + start_step)
  key, k_init = jax.random.split(key)
  ts = init_state(params, k_init)
  t0 = time.time()
  last = dict(save=t0, eval={}, eval_step=None, training={},
              time_to_criterion=manifest.get("time_to_criterion") if resume else None,
              best=(checkpoints.read_manifest(best)["metrics"].get("eval/episode_success", -1.0)
                    if resume and best.exists() else -1.0))
  sources = {name: dict(checkpoint=str(getattr(cfg, f"{name}_checkpoint")),
                        env_steps=m.get("env_steps"), git_revision=m.get("git_revision"))
             for name, m in sources.items()}

  def setup_params(ts):
    return ts.normalizer, ts.params.policy, ts.params.value

  def save(where, step):
    checkpoints.save(where, setup_params(ts), dict(
        config=cfg.to_dict(), seed=int(cfg.ppo.seed), env_steps=step,
        wall_clock_s=round(start_wall + time.time() - t0, 1), metrics=last["eval"],
        metrics_env_steps=last["eval_step"], training_metrics=last["training"],
        time_to_criterion=last["time_to_criterion"], frozen_policies=sources, gamma=gamma,
        git_revision=revision))

  def evaluate(step):
    policies = controller.stack(frozen.walk, (ts.normalizer, ts.params.policy), frozen.target)
    result, switches = evaluate_system(policies, jax.random.PRNGKey(int(cfg.ppo.seed) + 1))
    summary = system.switch_summary(result, switches)
    metrics = {"eval/episode_success": summary["success"] / 100.0,
               "eval/episode_distance": summary["distance"] / 100.0,
               "eval/episode_fell": summary["fell"] / 100.0,
               "eval/switched": summary["switched"] / 100.0,
               "eval/mean_switch_x": summary["mean_switch_x"] if summary["mean_switch_x"] is not None
               else math.nan}
    last["eval"], last["eval_step"] = metrics, step
    wall = start_wall + time.time() - t0
    if last["time_to_criterion"] is None and metrics["eval/episode_success"] >= cfg.success_criterion:
      last["time_to_criterion"] = dict(env_steps=step, wall_clock_s=round(wall, 1),
                                       eval_success=metrics["eval/episode_success"])
    logger.log(step, metrics, wall)
    if metrics["eval/episode_success"] > last["best"]:
      last["best"] = metrics["eval/episode_success"]
      save(best, step)

  step = start_step
  if not resume:
    evaluate(step)   # the initialisation: the walk policy that never switches (or random)
  for i in range(iterations):
    tick = time.time()
    key, k = jax.random.split(key)
    ts, metrics = iteration(ts, frozen, k)
    step += per_iteration
    scalars = {k: float(v) for k, v in metrics.items()}
    scalars["episode/sps"] = per_iteration / max(time.time() - tick, 1e-9)
    last["training"] = scalars
    logger.log(step, scalars, start_wall + time.time() - t0)
    if (i + 1) % int(cfg.ppo.eval_every) == 0 or i + 1 == iterations:
      evaluate(step)
    if time.time() - last["save"] >= 60.0 * cfg.checkpoint_minutes:
      save(latest, step)
      last["save"] = time.time()
  save(latest, step)
  logger.close()
  return setup_params(ts), last["eval"]


def load(walk_checkpoint, target_checkpoint, setup_checkpoint, heading_hold=None,
         start_x_from=None):
  """(system.Setup with the trained setup policy, system env) for evaluation (`heading_hold`,
  `start_x_from`: system_env_config's)."""
  manifest = checkpoints.read_manifest(setup_checkpoint)
  cfg = ml_collections.ConfigDict(manifest["config"])
  if cfg.get("kind") != "setup":
    raise ValueError(f"{setup_checkpoint} holds a {cfg.get('kind', 'walk')} policy, not a setup policy")
  cfg.walk_checkpoint, cfg.target_checkpoint = str(walk_checkpoint), str(target_checkpoint)
  frozen, walk_params, walk_cfg, target_cfg, _ = load_frozen(cfg)
  system_env = env_lib.BipedEnv(system_env_config(cfg, walk_cfg, target_cfg, heading_hold,
                                                  start_x_from))
  nets = make_networks(system_env, walk_cfg, target_cfg)
  like = initial_params(cfg, nets, walk_params, jax.random.PRNGKey(0))
  normalizer, policy, _ = checkpoints.load(setup_checkpoint, like=like)
  policies = controller.stack(frozen.walk, (normalizer, policy), frozen.target)
  return system.Setup(policies, nets.setup.policy_network.apply,
                      nets.setup.parametric_action_distribution), system_env
