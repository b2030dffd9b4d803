"""The setup policy's PPO loss: Brax's GAE, clipped surrogate, value loss and entropy bonus, each
a mean over the setup policy's own transitions (kept-control steps in place, and the held-back
switching transitions once whole)."""
from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from brax.training.agents.ppo import losses as brax_losses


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
  # Held-back switching transitions made whole because the setup policy decided again (at
  # resume_next_obs, which their return bootstraps on); None where that cannot happen (one artifact).
  resume_obs: Any = None
  resume_log_prob: jax.Array = None
  resume_reward: jax.Array = None
  resume_mask: jax.Array = None
  resume_next_obs: Any = None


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

  # Groups of transitions, concatenated along time: (mask, advantage, value target, value,
  # new and behaviour log-probabilities, switch logits).
  groups = [(batch.mask, advantages, vs, baseline, new_log_prob, batch.log_prob, outputs[..., -1])]

  def switching(obs, reward, old_log_prob, mask, next_obs=None):
    # A switching transition's action is the switch bit alone. Completed at the end of its sum it
    # is terminal (its return is its extended reward); resumed, it bootstraps on the setup value
    # where the setup policy decides again.
    out, base = policy(obs), value(obs)
    ret = reward if next_obs is None else reward + gamma * jax.lax.stop_gradient(value(next_obs))
    groups.append((mask, ret - jax.lax.stop_gradient(base), ret, base,
                   jax.nn.log_sigmoid(out[..., -1]), old_log_prob, out[..., -1]))

  switching(batch.switch_obs, batch.switch_reward, batch.switch_log_prob, batch.switch_mask)
  if batch.resume_mask is not None:
    switching(batch.resume_obs, batch.resume_reward, batch.resume_log_prob, batch.resume_mask,
              batch.resume_next_obs)
  mask, adv, target, values, new_lp, old_lp, logits = (
      jnp.concatenate(column, axis=1) for column in zip(*groups))
  # Steps that are masked out get ratio 1 (not exp of whatever their stale log-probabilities give).
  ratio = jnp.exp(jnp.where(mask > 0, new_lp - old_lp, 0.0))
  mean = _masked_mean(adv, mask)
  adv = (adv - mean) / (jnp.sqrt(_masked_mean(jnp.square(adv - mean), mask)) + 1e-8)
  surrogate = jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - p.clipping_epsilon,
                                                1 + p.clipping_epsilon) * adv)
  policy_loss = -_masked_mean(surrogate, mask)
  v_loss = 0.5 * 0.5 * _masked_mean(jnp.square(target - values), mask)   # Brax: 0.5 * vf_coef 0.5
  # Entropy: the switch bit's everywhere, the torques' where the setup policy kept control.
  p_switch = jax.nn.sigmoid(logits)
  bernoulli = -(p_switch * jax.nn.log_sigmoid(logits) + (1 - p_switch) * jax.nn.log_sigmoid(-logits))
  torques = dist.entropy(outputs[..., :-1], key)
  entropy = _masked_mean(bernoulli, mask) + _masked_mean(torques, batch.mask)
  total = policy_loss + v_loss - p.entropy_cost * entropy
  return total, dict(policy_loss=policy_loss, v_loss=v_loss, entropy=entropy,
                     transitions=jnp.sum(mask), kl_approx=_masked_mean(-jnp.log(ratio), mask))
