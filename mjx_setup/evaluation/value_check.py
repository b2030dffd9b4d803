"""Is the target policy's value function accurate on its own states, and not on the walk policy's?

The setup policy's AWTV reward weights the target's value by how well the value function predicts
the target's reward at a state: with the TD error A_hat = r_t + gamma V(s_t+1) - V(s_t), the
weight is 1 - min(alpha A_hat^2, 1), alpha = 0.15 (the paper). Its premise is that |A_hat| is
small on states the target policy visits and large on states it never sees. This module measures
both in one jitted batch each:
  * "target": the target policy alone from its own start distribution on the full artifact,
    r_t = its own reward;
  * "walk_near": the walk policy walking up to the artifact in the switching system's env (the
    paper's start distribution), on the steps within the oracle's detection distance, r_t = the
    target's reward on those steps (env metric "target_reward"), V = the target's value.
Only a fall is terminal (V(s_t+1) = 0). An evaluation episode also ends at success, but the target
trained on episodes that go on past it (training_config.run_config: end_on_success False), so its value
at the success step is the return of standing on: bootstrapping there is what it was trained for.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mjx_setup.policies import controller
from mjx_setup.policies import saved
from mjx_setup.policies import system
from mjx_setup.sim import env as env_lib
from mjx_setup.sim import rollouts
from mjx_setup.training import config as training_config
from mjx_setup.training import setup_rewards


def td_error(reward, value, next_value, fell, gamma: float):
  """setup_rewards.td_error (A_hat), with V(s_t+1) = 0 after a fall only (see the module docstring)."""
  return setup_rewards.td_error(
      setup_rewards.StepScores(target_reward=reward, value=value, next_value=next_value * (1.0 - fell),
                               setup_action=None, target_action=None), gamma)


def td_errors(env, act, value_fn, reward_fn, mask_fn, gamma: float, key, episodes: int,
              horizon: int, info=None) -> np.ndarray:
  """TD errors of `value_fn(obs) -> (B,)` on the steps of a batched rollout where `mask_fn(state)`
  holds, each env until its first done. `act(state, key) -> (action, state)` as in rollouts.run;
  `reward_fn(next_state) -> (B,)` the r_t the value function is judged against."""
  wrapped = env_lib.vmapped(env)

  @jax.jit
  def go(key):
    state = wrapped.reset(rollouts.start_keys(key, episodes))
    state.info.update(info or {})

    def body(carry, k):
      state, alive = carry
      action, state = act(state, k)
      nxt = wrapped.step(state, action)
      done = nxt.done > 0
      td = td_error(reward_fn(nxt), value_fn(state.obs), value_fn(nxt.obs), nxt.metrics["fell"], gamma)
      keep = alive & mask_fn(state)
      return (nxt, alive & ~done), (td, keep)

    _, (td, keep) = jax.lax.scan(body, (state, jnp.ones(episodes, bool)),
                                 jax.random.split(jax.random.split(key)[1], horizon))
    return td, keep

  td, keep = (np.asarray(a) for a in go(key))
  return td[keep]


def summary(td: np.ndarray) -> dict:
  return {"steps": int(td.size), "mean_abs_td": round(float(np.abs(td).mean()), 4) if td.size else None,
          "median_abs_td": round(float(np.median(np.abs(td))), 4) if td.size else None,
          "mean_awtv_weight": round(float(np.asarray(setup_rewards.awtv_weight(jnp.asarray(td))).mean()), 4)
          if td.size else None}


def check(walk_checkpoint, target_checkpoint, key, episodes: int = 100) -> dict:
  """{"target": summary, "walk_near": summary, "gamma": g}: see the module docstring."""
  (t_norm, t_policy, t_value), t_cfg, _ = saved.load_params(target_checkpoint)
  target_env = env_lib.BipedEnv(training_config.eval_env_config(t_cfg.env))
  nets = saved.network_factory(t_cfg.ppo)(
      target_env.observation_size, target_env.action_size,
      preprocess_observations_fn=saved.observation_normalizer(t_cfg))
  value_fn = lambda obs: nets.value_network.apply(t_norm, t_value, obs)
  gamma = float(t_cfg.ppo.discounting)
  mode = nets.parametric_action_distribution.mode

  target_act = lambda state, k: (mode(nets.policy_network.apply(t_norm, t_policy, state.obs)), state)
  own = td_errors(target_env, target_act, value_fn, lambda s: s.reward,
                  lambda s: jnp.ones(s.done.shape, bool), gamma, key, episodes,
                  int(t_cfg.ppo.episode_length))

  # The walk policy alone in the system env: its setup slot is the walk policy (never switches).
  setup, system_env = system.load(walk_checkpoint, target_checkpoint)
  walk_only = jax.tree.map(lambda x: jnp.stack([x[controller.DEFAULT]] * 3), setup.policies)
  walk_setup = setup._replace(policies=controller.Policies(*walk_only))
  oracle = jax.vmap(system_env.oracle)
  near = lambda s: oracle(s.pipeline_state).detected
  horizon = int(np.ceil((max(system_env.config.start_x) + 1.0) / 0.3 / system_env.dt))  # >= 0.3 m/s
  walk = td_errors(system_env, system.act(system_env, walk_setup), value_fn,
                   lambda s: s.metrics["target_reward"], near, gamma, key, episodes, horizon,
                   system.initial_info(episodes))
  return {"target": summary(own), "walk_near": summary(walk), "gamma": gamma}
