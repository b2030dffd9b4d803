"""The setup policy's rewards (the paper's "Setup Policy Reward" and its alternatives) and the
extended reward.

Each variant scores one control step of the switching system, batched, from what the controller
has at that step: the target policy's own reward r_t (the env's metric "target_reward"), the
target's value function at s_t and s_t+1 (0 after a terminal step), and the setup and target
policies' actions at s_t:
  original       r_t
  constant       `constant` per step (1.5: a survival bonus)
  target_torque  exp(-`torque_scale` * mean_j (a_setup_j - a_target_j)^2): act like the target
                 would here (actions in [-1, 1]; the mean over the 12 joints keeps it in (0, 1])
  target_value   beta * V(s_t)
  awtv           (1 - min(alpha * A_hat^2, 1)) * beta * V(s_t), A_hat = r_t + gamma V(s_t+1) - V(s_t):
                 the paper's Advantage Weighted Target Value (alpha 0.15, beta 0.01)

Extended reward (`extend`): once the setup policy has switched to the target, every later step's
reward is added to the setup policy's switching transition, which is held back until it is whole.
Algorithm 1 adds r_hat whenever the current policy is not the setup policy, so after tau_theta the
walk policy's steps count too: `extend_until` "episode" (the default) sums to the episode's end
(a fall or the time limit; the goal too with setup_ppo.py's `end_on_goal`); "handback" stops where
the target hands back to walk (our first reading, under which the setup policy learned never to
switch: docs/history.md, "Setup policy").
Algorithm 1 as printed stores the switching step's reward and then adds it once more (the current
policy is already the target when the "not setup" test runs); we count it once. Our oracle stops
"detecting" once the base passes the block's end, which happens in the air; Algorithm 1's outer
"terrain detected" test would then drop the landing, so the sum does not depend on detection.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import ml_collections

REWARDS = ("original", "constant", "target_torque", "target_value", "awtv")
EXTEND_UNTIL = ("episode", "handback")


def default_params() -> ml_collections.ConfigDict:
  return ml_collections.ConfigDict(dict(
      name="awtv",          # one of REWARDS
      alpha=0.15,           # AWTV: weight 1 - min(alpha A_hat^2, 1) (paper)
      beta=0.01,            # AWTV and target_value: scale of the target's value (paper)
      constant=1.5,         # constant: reward per step (paper)
      torque_scale=2.0,     # target_torque: exp(-2 (a_setup - a_target)^2) (paper)
      extended=True,        # the extended reward (False: --no-extended-reward)
      extend_until="episode",   # the extended reward's end: "episode" or "handback" (see above)
  ))


def check(params) -> None:
  if params.name not in REWARDS:
    raise ValueError(f"unknown setup reward {params.name!r}; expected one of {REWARDS}")
  if params.extend_until not in EXTEND_UNTIL:
    raise ValueError(f"unknown extend_until {params.extend_until!r}; expected one of {EXTEND_UNTIL}")


class StepScores(NamedTuple):
  """What the rewards see of one control step, each (B,) unless said."""
  target_reward: jax.Array   # r_t, the target policy's own reward
  value: jax.Array           # V(s_t), the target's value function
  next_value: jax.Array      # V(s_t+1), 0 after a terminal step
  setup_action: jax.Array    # (B, 12) the setup policy's action at s_t
  target_action: jax.Array   # (B, 12) the target policy's action at s_t


def td_error(scores: StepScores, gamma: float) -> jax.Array:
  """A_hat = r_t + gamma V(s_t+1) - V(s_t), the target value function's TD error."""
  return scores.target_reward + gamma * scores.next_value - scores.value


def awtv_weight(td, alpha: float = 0.15) -> jax.Array:
  """1 - min(alpha * A_hat^2, 1): how far AWTV trusts the target's value at this step."""
  return 1.0 - jnp.minimum(alpha * jnp.square(td), 1.0)


def reward(scores: StepScores, gamma: float, params) -> jax.Array:
  """The configured variant's reward of each env's step (see the module docstring)."""
  check(params)
  name = params.name
  if name == "original":
    return scores.target_reward
  if name == "constant":
    return jnp.full_like(scores.value, params.constant)
  if name == "target_torque":
    gap = jnp.mean(jnp.square(scores.setup_action - scores.target_action), axis=-1)
    return jnp.exp(-params.torque_scale * gap)
  if name == "target_value":
    return params.beta * scores.value
  return awtv_weight(td_error(scores, gamma), params.alpha) * params.beta * scores.value


def extend(pending_reward, pending, switched, step_reward, end, extended: bool = True):
  """One control step of the extended reward for a batch of envs (all (B,)).

  pending:        a switching transition is waiting for its reward; `pending_reward` is its sum
  switched:       the setup policy switched to the target at this step (its transition starts
                  with this step's reward)
  step_reward:    this step's reward
  end:            the extended reward's sum ends with this step (`extend_until`)
  Returns (pending_reward, pending, completed): where `completed`, the transition is whole and its
  reward is the returned `pending_reward`. Without `extended`, a switching transition's reward is
  its own step's only (it still completes at the same end, so both variants share one path).
  """
  added = jnp.where(pending & extended, step_reward, 0.0)
  total = jnp.where(switched, step_reward, pending_reward + added)
  waiting = pending | switched
  return total, waiting & ~end, waiting & end
