"""The switching controller on hand-made states: roles, masked selection, setup-policy surgery."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.acme import running_statistics

from mjx_setup.policies import controller as C
from mjx_setup.policies import networks

OBS_SIZE = {"state": (51,), "pixels/depth": (48, 48, 1)}


D, S, T = C.DEFAULT, C.SETUP, C.TARGET
JUMP_ONLY = C.RoleTable(artifacts=("jump",), codes=(1,), engages=(True,), hands_back=(True,),
                        handback_phase=(1.0,), motion=(1,), own_clock=(True,), entry=(0, 1, 2))
# Jump (hands back), gaps (keeps control), stairs (no policies: the walk acts on it), hurdles.
MANY = C.RoleTable(artifacts=("jump", "gaps", "stairs", "hurdles"), codes=(1, 2, 4, 3),
                   engages=(True, True, False, True), hands_back=(True, False, False, False),
                   handback_phase=(1.0, 0.0, 0.0, 0.0), motion=(1, 0, 0, 0),
                   own_clock=(True, False, False, False), entry=(0, 1, 2, 3, 4, 0, 0, 5, 6))


def _step(table, cases, expected):
  """Runs controller.step on rows (kind, pair, engaged, index, code, detected, tau_theta, phase,
  logit of the acting pair) and returns (kind, pair, engaged) per row."""
  kind, pair, engaged, index, code, detected, tau, phase, logit = (np.array(c) for c in zip(*cases))
  # The row's logit is that of the pair it ends up with; every other pair's has the opposite sign,
  # so reading another pair's setup logit would flip the outcome.
  logits = np.repeat(-logit[:, None], len(table.artifacts), axis=1).astype(np.float32)
  final_pair = [want[1] for want in expected]
  logits[np.arange(len(cases)), final_pair] = logit
  got = C.step(table, C.ControlState(jnp.asarray(kind), jnp.asarray(pair), jnp.asarray(engaged)),
               jnp.asarray(index), jnp.asarray(code), jnp.asarray(detected), jnp.asarray(tau),
               jnp.asarray(phase, jnp.float32), jnp.asarray(logits))
  return [tuple(int(x) for x in row) for row in zip(*(np.asarray(g) for g in got))]


def test_one_artifact_roles_switch_exactly_on_the_documented_conditions():
  #  kind pair eng idx code det  tau  phase logit  -> (kind, pair, engaged)
  cases = [((D, 0, -1, 0, 1, False, False, 0.0, 5.0), (D, 0, -1)),  # nothing detected: walk on
           ((D, 0, -1, 0, 1, True, False, 0.0, -1.0), (S, 0, 0)),   # detected -> setup
           ((D, 0, -1, 0, 1, True, False, 0.0, 1.0), (T, 0, 0)),    # and it switches at once
           ((S, 0, 0, 0, 1, True, False, 0.0, -0.1), (S, 0, 0)),    # setup holds while tau_phi says no
           ((S, 0, 0, 0, 1, True, False, 0.0, 0.1), (T, 0, 0)),     # tau_phi -> target
           ((S, 0, 0, 0, 1, False, True, 1.0, -1.0), (S, 0, 0)),    # tau_theta means nothing to setup
           ((T, 0, 0, 0, 1, True, False, 1.0, -5.0), (T, 0, 0)),    # target holds until tau_theta
           ((T, 0, 0, 1, 0, False, True, 0.5, -5.0), (T, 0, 0)),    # ... and its motion has run
           ((T, 0, 0, 1, 0, False, True, 1.0, -5.0), (D, 0, 0)),    # both -> back to the walk
           ((T, 0, 0, 0, 1, False, False, 1.0, 5.0), (T, 0, 0))]    # a switch logit means nothing to it
  assert _step(JUMP_ONLY, *zip(*cases)) == [want for _, want in cases]


def test_many_artifacts_pick_their_pair_and_follow_their_hand_back_rules():
  #  kind pair eng idx code det  tau  phase logit  -> (kind, pair, engaged)
  cases = [((D, 0, -1, 0, 2, True, False, 0.0, -1.0), (S, 1, 0)),   # gaps detected -> setup_gaps
           ((D, 0, -1, 2, 3, True, False, 0.0, 1.0), (T, 3, 2)),    # hurdles, and switches at once
           ((D, 0, 0, 1, 4, True, False, 0.0, 5.0), (D, 0, 1)),     # stairs: no policies, walk on
           ((T, 1, 0, 0, 2, True, True, 1.0, -1.0), (T, 1, 0)),     # gaps' target: no hand-back
           ((T, 1, 0, 1, 5, False, True, 1.0, -1.0), (T, 1, 0)),    # ... it keeps control on flat
           ((T, 1, 0, 1, 1, True, False, 0.0, -1.0), (S, 0, 1)),    # ... until the next (jump) -> setup_jump
           ((T, 1, 0, 1, 4, True, False, 0.0, -1.0), (D, 1, 1)),    # ... or stairs -> the walk
           ((S, 0, 1, 2, 2, True, False, 0.0, -1.0), (S, 1, 2)),    # a setup meets the next artifact
           ((T, 0, 1, 2, 0, False, True, 1.0, -1.0), (D, 0, 1)),    # the jump's target hands back
           ((D, 0, 1, 2, 3, True, False, 0.0, -1.0), (S, 3, 2))]    # and the walk engages the next
  assert _step(MANY, *zip(*cases)) == [want for _, want in cases]
  # Each role's entry in the stacked policies; the fallback's roles are the walk's.
  assert MANY.names == ("walk", "setup_jump", "target_jump", "setup_gaps", "target_gaps",
                        "setup_stairs", "target_stairs", "setup_hurdles", "target_hurdles")
  kinds, pairs = jnp.array([D, S, T, S, T, S, T]), jnp.array([3, 0, 0, 1, 1, 3, 3])
  np.testing.assert_array_equal(np.asarray(C.entry_of(MANY, kinds, pairs)), [0, 1, 2, 3, 4, 5, 6])
  assert C.setup_entries(MANY) == (1, 3, 0, 5)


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
