"""brax.training.agents.ppo.train runs on the project's env (tiny: a few hundred env steps)."""
import functools

import jax
import numpy as np
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import train as ppo

from mjx_setup import env as E


def test_brax_ppo_trains_on_the_env_with_batched_depth():
  env = E.make(terrain="jump", depth="external")
  network_factory = functools.partial(
      ppo_networks.make_ppo_networks, policy_obs_key="state", value_obs_key="state",
      policy_hidden_layer_sizes=(32,), value_hidden_layer_sizes=(32,))
  progress = []
  make_policy, params, metrics = ppo.train(
      environment=env, num_timesteps=320, episode_length=40, num_envs=8, num_eval_envs=4,
      batch_size=8, num_minibatches=2, unroll_length=5, num_updates_per_batch=1, num_evals=2,
      network_factory=network_factory, wrap_env_fn=E.wrap, normalize_observations=True, seed=0,
      progress_fn=lambda step, m: progress.append((step, m)))
  assert [step for step, _ in progress] == [0, 320]
  assert np.isfinite(float(metrics["eval/episode_reward"]))
  for key in ("eval/episode_progress", "eval/episode_reward/alive", "eval/episode_success"):
    assert key in metrics
  # The trained policy acts on the env's observation dict.
  state = jax.jit(env.reset)(jax.random.PRNGKey(0))
  action, _ = make_policy(params, deterministic=True)(state.obs, jax.random.PRNGKey(1))
  assert action.shape == (12,) and np.all(np.abs(np.asarray(action)) <= 1.0)
