"""Setup PPO's transitions (Algorithm 1) step by step, on plain arrays: the held-back switching
transition and its extended reward for any number of switches per episode, and the in-place
flags (mask, truncation vs termination) with Brax's GAE bootstrapping on them."""
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.agents.ppo import losses as brax_losses

from mjx_setup.training import setup_ppo

T = 12


def run(decided, switched, end, extended=True, envs=1):
  """Steps `setup_ppo.hold_back` through one env's episode (per-step bool lists). Rewards are
  r_t = t + 1 and the observation at t is t, so sums and obs say which steps a transition holds.
  Returns [(step, "ended" | "resumed", obs, reward, log_prob)] of every completed transition."""
  pending = setup_ppo.Pending(obs=jnp.zeros((envs, 1)), log_prob=jnp.zeros(envs),
                              reward=jnp.zeros(envs), waiting=jnp.zeros(envs, bool))
  done = []
  for t in range(len(decided)):
    b = lambda v: jnp.full(envs, bool(v))
    pending, ended, resumed = setup_ppo.hold_back(
        pending, jnp.full((envs, 1), float(t)), jnp.full(envs, -0.1 * t), b(decided[t]),
        b(switched[t]), jnp.full(envs, t + 1.0), b(end[t]), extended)
    for kind, c in (("resumed", resumed), ("ended", ended)):
      if float(c.mask[0]) > 0:
        done.append((t, kind, float(c.obs[0, 0]), float(c.reward[0]), float(c.log_prob[0])))
  assert not bool(pending.waiting[0]), "a transition is still held back after the episode's end"
  return done


def steps(*on, n=T):
  return [t in on for t in range(n)]


def test_one_switch_carries_its_reward_across_the_handback_to_the_episode_end():
  # Setup decides 0-3 and switches at 3; the target acts 4-6 and hands back at 7 (not an end
  # under extend_until "episode"); the walk acts on to the episode's end at 11.
  done = run(decided=steps(0, 1, 2, 3), switched=steps(3), end=steps(11))
  assert done == [(11, "ended", 3.0, sum(range(4, 13)), pytest.approx(-0.3))]


def test_without_the_extended_reward_a_switch_keeps_its_own_step_only():
  done = run(decided=steps(0, 1, 2, 3), switched=steps(3), end=steps(11), extended=False)
  assert done == [(11, "ended", 3.0, 4.0, pytest.approx(-0.3))]


def test_extend_until_handback_ends_the_sum_where_the_target_hands_back():
  # setup_ppo passes end = the hand-back under extend_until "handback" (the env then restarts).
  done = run(decided=steps(0, 1, 2), switched=steps(2), end=steps(6))
  assert done == [(6, "ended", 2.0, sum(range(3, 8)), pytest.approx(-0.2))]


def test_a_second_switch_in_one_episode_neither_overwrites_nor_double_counts_the_first():
  # Switch at 2 (first artifact); the setup policy decides again at 5-7 (the next artifact) and
  # switches at 7; the episode ends at 11.
  done = run(decided=steps(0, 1, 2, 5, 6, 7), switched=steps(2, 7), end=steps(11))
  first, second = done
  # The first is whole where the setup policy decides again: rewards of steps 2-4 (r = 3, 4, 5).
  assert first == (5, "resumed", 2.0, 3.0 + 4.0 + 5.0, pytest.approx(-0.2))
  # The second holds steps 7-11 only.
  assert second == (11, "ended", 7.0, sum(range(8, 13)), pytest.approx(-0.7))
  # Every step's reward after a switch lands in exactly one switching transition.
  assert first[3] + second[3] == sum(r + 1 for r in (2, 3, 4, 7, 8, 9, 10, 11))


def test_a_switch_at_the_step_the_first_resumes_and_the_episode_ends_completes_both():
  done = run(decided=steps(0, 1, 2, 5), switched=steps(2, 5), end=steps(5))
  assert done == [(5, "resumed", 2.0, 3.0 + 4.0 + 5.0, pytest.approx(-0.2)),
                  (5, "ended", 5.0, 6.0, pytest.approx(-0.5))]


def test_a_switch_on_the_last_step_completes_at_once():
  done = run(decided=steps(0, 1, 2, 3, 4), switched=steps(4), end=steps(4))
  assert done == [(4, "ended", 4.0, 5.0, pytest.approx(-0.4))]


def test_envs_are_independent():
  # Two envs: the first switches at 1 and ends at 3; the second never switches.
  pending = setup_ppo.Pending(obs=jnp.zeros((2, 1)), log_prob=jnp.zeros(2), reward=jnp.zeros(2),
                              waiting=jnp.zeros(2, bool))
  masks = []
  for t, (switch, end) in enumerate(((False, False), (True, False), (False, False), (False, True))):
    pending, ended, resumed = setup_ppo.hold_back(
        pending, jnp.full((2, 1), float(t)), jnp.zeros(2), jnp.asarray([t <= 1, True]),
        jnp.asarray([switch, False]), jnp.ones(2), jnp.asarray([end, end]))
    masks.append((np.asarray(ended.mask), np.asarray(resumed.mask)))
  np.testing.assert_array_equal(masks[3][0], [1.0, 0.0])
  assert sum(float(r.sum()) for _, r in masks) == 0.0
  assert float(pending.reward[0]) == 3.0


def test_in_place_flags_and_brax_gae_bootstrap_on_truncation_not_termination():
  kept = jnp.asarray([True, True, False, True, True, True])
  terminal = jnp.asarray([False, False, False, False, True, False])
  truncated = jnp.asarray([False, False, False, False, False, True])
  flags = setup_ppo.in_place(kept, terminal, truncated)
  np.testing.assert_array_equal(flags["mask"], [1, 1, 0, 1, 1, 0])          # kept, not cut
  np.testing.assert_array_equal(flags["truncation"], [0, 0, 1, 0, 0, 1])    # not decided, time limit
  np.testing.assert_array_equal(flags["termination"], [0, 0, 0, 0, 1, 0])   # the fall
  rewards = jnp.asarray([1.0, 1.0, 100.0, 1.0, 1.0, 1.0])
  values = jnp.asarray([0.0, 0.0, 5.0, 0.0, 3.0, 7.0])
  gamma = 0.9
  vs, adv = brax_losses.compute_gae(
      truncation=flags["truncation"][:, None], termination=flags["termination"][:, None],
      rewards=rewards[:, None], values=values[:, None], bootstrap_value=jnp.asarray([2.0]),
      lambda_=1.0, discount=gamma)
  vs, adv = np.asarray(vs[:, 0]), np.asarray(adv[:, 0])
  # Before a step the setup policy did not decide, the return bootstraps on the value there; the
  # reward of that step (the target's or walk's, 100) is not the setup policy's.
  assert vs[1] == pytest.approx(1.0 + gamma * 5.0)
  assert vs[0] == pytest.approx(1.0 + gamma * vs[1])
  # A fall is terminal: no bootstrap past it.
  assert vs[4] == pytest.approx(1.0)
  assert vs[3] == pytest.approx(1.0 + gamma * 1.0)
  # Cut steps carry no advantage (and are masked out of the loss anyway).
  assert adv[2] == 0.0 and adv[5] == 0.0
