"""The switching controller on hand-made states: roles, masked selection, setup-policy surgery."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.acme import running_statistics

from mjx_setup import controller as C
from mjx_setup import networks

OBS_SIZE = {"state": (51,), "pixels/depth": (48, 48, 1)}


def test_roles_switch_exactly_on_the_documented_conditions():
  D, S, T = C.DEFAULT, C.SETUP, C.TARGET
  #            role  detected terminated switch_logit -> expected
  cases = [(D, False, False, 5.0, D),    # nothing detected: walk on (a switch logit is ignored)
           (D, True, False, -1.0, S),    # detected -> setup
           (D, True, False, 1.0, T),     # detected and the setup policy switches at once
           (S, True, False, -0.1, S),    # setup holds while tau_phi says no
           (S, True, False, 0.1, T),     # tau_phi -> target
           (S, False, True, -1.0, S),    # tau_theta means nothing to the setup policy
           (T, True, False, -5.0, T),    # target holds until tau_theta
           (T, False, True, -5.0, D),    # tau_theta -> back to the default policy
           (T, False, False, 5.0, T)]    # a switch logit means nothing to the target
  role, det, term, logit, expected = (np.array(c) for c in zip(*cases))
  got = C.step_roles(jnp.asarray(role), jnp.asarray(det), jnp.asarray(term), jnp.asarray(logit, jnp.float32))
  np.testing.assert_array_equal(np.asarray(got), expected)


def test_select_takes_each_envs_role():
  per_role = jnp.arange(3 * 4 * 2, dtype=jnp.float32).reshape(3, 4, 2)
  role = jnp.array([0, 2, 1, 2])
  got = np.asarray(C.select(per_role, role))
  np.testing.assert_array_equal(got, np.asarray(per_role)[np.asarray(role), np.arange(4)])
  # A role that does not act may hold anything: its NaN or inf stays out of the other envs.
  broken = per_role.at[0, 1].set(jnp.nan).at[1, 3].set(jnp.inf)
  got = np.asarray(jax.jit(C.select)(broken, role))
  np.testing.assert_array_equal(got, np.asarray(per_role)[np.asarray(role), np.arange(4)])
  assert np.isnan(np.asarray(C.select(broken, jnp.array([0, 0, 1, 2])))[1]).all()   # unless it acts


@pytest.fixture(scope="module")
def walk_policy():
  nets = networks.make_ppo_networks(OBS_SIZE, 12, running_statistics.normalize,
                                    policy_hidden_layer_sizes=(16,))
  with_switch = networks.make_ppo_networks(OBS_SIZE, 12, running_statistics.normalize,
                                           policy_hidden_layer_sizes=(16,), switch_output=True)
  params = nets.policy_network.init(jax.random.PRNGKey(0))
  stats = running_statistics.init_state({"state": jax.ShapeDtypeStruct((51,), jnp.float32)})
  normalizer = running_statistics.update(stats, {"state": jax.random.normal(jax.random.PRNGKey(1), (32, 51))})
  obs = {"state": jax.random.normal(jax.random.PRNGKey(2), (5, 51)),
         "pixels/depth": jax.random.uniform(jax.random.PRNGKey(3), (5, 48, 48, 1))}
  return (nets.policy_network.apply, with_switch.policy_network.apply), normalizer, params, obs


def test_setup_policy_initialised_from_walk_acts_as_walk_and_never_switches(walk_policy):
  (walk_apply, setup_apply), normalizer, params, obs = walk_policy
  setup = C.with_switch_output(params)
  walk_out = walk_apply(normalizer, params, obs)
  setup_out = setup_apply(normalizer, setup, obs)
  np.testing.assert_array_equal(np.asarray(setup_out[:, :-1]), np.asarray(walk_out))
  np.testing.assert_allclose(np.asarray(setup_out[:, -1]), C.NEVER_SWITCH_LOGIT)


def test_stacked_policies_give_each_role_its_own_output(walk_policy):
  (_, apply), normalizer, params, obs = walk_policy
  other = jax.tree.map(lambda x: x + 0.1, params)
  policies = C.stack((normalizer, C.with_switch_output(params)),
                     (normalizer, C.with_switch_output(other, logit=3.0)),
                     (normalizer, C.with_switch_output(params)))
  outs = C.role_outputs(apply, policies, obs)
  assert outs.shape == (3, 5, 25)
  chosen = C.select(outs, jnp.array([0, 1, 1, 2, 0]))
  np.testing.assert_allclose(np.asarray(chosen[1]), np.asarray(apply(normalizer, C.with_switch_output(other, 3.0), obs)[1]),
                             rtol=1e-5)
  with pytest.raises(ValueError, match="target policy's params do not match"):
    C.stack((normalizer, C.with_switch_output(params)), (normalizer, C.with_switch_output(params)),
            (normalizer, params))
