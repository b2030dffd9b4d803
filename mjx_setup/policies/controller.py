"""The switching controller: which frozen policy acts, per env, as a masked selection (no Python flow).

Roles are data. A `RoleTable` names the system's roles: the walk policy, then for each artifact
its setup and its target policy (`RoleTable.names`: walk, setup_jump, target_jump, setup_gaps, ...).
Their (normalizer, params) are the entries of one stacked `Policies` pytree (leading axis =
entry), so one network apply over the stack gives every role's output and a per-env index picks
one. Roles that share a policy (an artifact without its own policies falls back to the walk) share
an entry: `RoleTable.entry` maps each role to its entry. All networks share a shape: the setup
policy has one extra output, the switch logit tau_phi, and the walk and target policies get the
same output column padded with a constant "never switch" logit (`with_switch_output`).

Each env's controller state is its role kind (DEFAULT, SETUP or TARGET), the artifact `pair`
whose setup or target acts, and the oracle index of the artifact it engaged. One control step
(`step`):
  1. the oracle detects an artifact while the walk acts, or one other than the engaged one
     (a target that keeps control meets the next artifact)   -> SETUP of that artifact's pair,
     or DEFAULT if it has no policies of its own (the walk acts on it)
  2. TARGET and its hand-back rule holds (tau_theta, for an artifact that hands back: the jump)
                                                            -> DEFAULT
  3. SETUP and its setup policy's tau_phi(s) > 0             -> TARGET  (it acts from s on)
The same function serves training (rollouts through the controller) and evaluation. With one
artifact the table is the paper's single-terrain system: walk, setup, target at entries 0, 1, 2.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mjx_setup.policies import networks

DEFAULT, SETUP, TARGET = 0, 1, 2   # role kinds
ROLES = ("default", "setup", "target")
NEVER_SWITCH_LOGIT = -20.0


class RoleTable(NamedTuple):
  """The roles of a switching system (module docstring); one value per artifact, in pair order."""
  artifacts: tuple          # artifact names
  codes: tuple              # their terrain codes (what the oracle reads)
  engages: tuple            # bool: it has its own setup and target policies
  hands_back: tuple         # bool: its target hands back to the walk at tau_theta
  handback_phase: tuple     # float: ... once its target's motion phase is at least this
  motion: tuple             # int: the env's expert motion its target follows (env.motion_names
                            # index; 0: the walk's gait)
  own_clock: tuple          # bool: that motion runs its own clock, restarted when it takes over
                            # (keyframes; a reshaped gait shares the walk's)
  entry: tuple              # per role (1 + 2 * artifacts): its entry in the stacked Policies
  target_hold: tuple = ()   # (stance, swing, lateral): the heading hold its target was trained
                            # under and keeps while it acts (zeros: none; (): none for any)

  def target_holds(self) -> np.ndarray:
    """(artifacts, 3) target_hold gains, zeros where none."""
    holds = np.zeros((len(self.artifacts), 3), np.float32)
    if self.target_hold:
      holds[:] = np.asarray(self.target_hold, np.float32)
    return holds

  @property
  def names(self) -> tuple:
    return ("walk",) + tuple(f"{kind}_{a}" for a in self.artifacts for kind in ("setup", "target"))


def role_index(kind, pair):
  """The role (RoleTable.names index) of role kind `kind` for artifact `pair`, per env."""
  return jnp.where(kind == DEFAULT, 0, 1 + 2 * pair + (kind == TARGET))


def entry_of(table: RoleTable, kind, pair):
  """The stacked Policies entry that acts, per env."""
  return jnp.asarray(table.entry, jnp.int32)[role_index(kind, pair)]


def setup_entries(table: RoleTable) -> tuple:
  """The Policies entry of each artifact's setup role, in pair order."""
  return tuple(table.entry[1 + 2 * p] for p in range(len(table.artifacts)))


class Policies(NamedTuple):
  """(normalizer, params) of the roles, each leaf stacked with a leading axis of entries."""
  normalizer: Any
  params: Any


def stack(*pairs) -> Policies:
  """Policies from (normalizer, params) pairs of identical structure and shapes (the first three
  of a single-artifact system: default, setup, target)."""
  shapes = [jax.tree.map(jnp.shape, p) for p in pairs]
  reference = shapes[min(1, len(shapes) - 1)]
  for i, shape in enumerate(shapes):
    if jax.tree.structure(shape) != jax.tree.structure(reference) or shape != reference:
      role = ROLES[i] if len(pairs) == 3 else f"entry {i}"
      raise ValueError(f"the {role} policy's params do not match the setup policy's shapes; pad "
                       "the walk and target policies with controller.with_switch_output")
  stacked = jax.tree.map(lambda *x: jnp.stack(x), *pairs)
  return Policies(normalizer=stacked[0], params=stacked[1])


def with_switch_output(params, logit: float = NEVER_SWITCH_LOGIT):
  """The policy params with one more output, a constant switch logit (zero weights, bias `logit`).

  Applied to the walk policy it gives the setup policy's initialisation: the same actions (the old
  outputs are untouched) and tau_phi never fires; applied to walk/target policies it makes them
  stackable with the setup policy.
  """
  layer = networks.output_layer(params)
  kernel = jnp.concatenate([layer["kernel"], jnp.zeros_like(layer["kernel"][:, :1])], axis=1)
  bias = jnp.concatenate([layer["bias"], jnp.full((1,), logit, layer["bias"].dtype)])
  return networks.with_output_layer(params, kernel, bias)


def with_gait_output(params, std: float = 0.3):
  """The policy params with one more action, the gait amplitude's (env `gait_amplitude_action`):
  its mean's column (zero weights and bias: tanh(0) = 0, the walk gait unchanged) after the
  motors' means, its scale's (zero weights, a bias giving `std`) after the motors' scales. Applied
  to the walk policy it keeps its actions; to walk and target it makes them stackable. Apply it
  before with_switch_output."""
  layer = networks.output_layer(params)
  kernel, bias = layer["kernel"], layer["bias"]
  n = kernel.shape[1] // 2
  column = jnp.zeros_like(kernel[:, :1])
  scale_bias = jnp.log(jnp.expm1(jnp.asarray([std - networks.MIN_STD], bias.dtype)))
  return networks.with_output_layer(
      params, jnp.concatenate([kernel[:, :n], column, kernel[:, n:], column], axis=1),
      jnp.concatenate([bias[:n], jnp.zeros((1,), bias.dtype), bias[n:], scale_bias]))


def role_outputs(apply_fn, policies: Policies, obs):
  """Every entry's raw network output for a batch: (entries, batch, outputs)."""
  return jax.vmap(apply_fn, in_axes=(0, 0, None))(policies.normalizer, policies.params, obs)


def select(per_entry, entry):
  """Per env, the entry of `per_entry` (entries, batch, ...) at its index `entry` (batch,): the
  masked selection. An index, not a weighted sum: a NaN or inf in a role that does not act cannot
  reach the action (0 * NaN is NaN)."""
  index = entry.reshape((1, -1) + (1,) * (per_entry.ndim - 2))
  return jnp.take_along_axis(per_entry, index, axis=0)[0]


def hands_back(table: RoleTable, pair, tau_theta, phase):
  """Per env: the target of artifact `pair` hands back to the walk now, by its artifact's rule
  (tau_theta once its motion's phase reaches the artifact's handback_phase; never, for an artifact
  whose target keeps control)."""
  return (jnp.asarray(table.hands_back)[pair] & tau_theta
          & (phase >= jnp.asarray(table.handback_phase, jnp.float32)[pair]))


class ControlState(NamedTuple):
  kind: jax.Array       # (B,) DEFAULT, SETUP or TARGET
  pair: jax.Array       # (B,) the artifact (RoleTable order) whose setup or target acts
  engaged: jax.Array    # (B,) the oracle index of the artifact last detected (-1: none yet)


def step(table: RoleTable, state: ControlState, index, code, detected, tau_theta, phase,
         switch_logits) -> ControlState:
  """One control step (module docstring), all arguments per env: the oracle's next artifact
  `index`, its terrain `code` and whether it is `detected`; tau_theta and the acting motion's
  `phase` now; `switch_logits` (B, artifacts), each artifact's setup policy's tau_phi logit."""
  kind, pair, engaged = state
  pair_of_code = np.full(max(table.codes) + 1 if table.codes else 1, -1, np.int32)
  pair_of_code[list(table.codes)] = np.arange(len(table.codes))
  found = jnp.asarray(pair_of_code)[jnp.clip(code, 0, pair_of_code.size - 1)]
  found = jnp.where(code < pair_of_code.size, found, -1)
  engages = (found >= 0) & jnp.asarray(table.engages)[jnp.maximum(found, 0)]
  fresh = detected & ((kind == DEFAULT) | (index != engaged))
  kind = jnp.where(fresh, jnp.where(engages, SETUP, DEFAULT), kind)
  pair = jnp.where(fresh & engages, found, pair)
  engaged = jnp.where(fresh, index, engaged)
  kind = jnp.where((kind == TARGET) & hands_back(table, pair, tau_theta, phase), DEFAULT, kind)
  logit = jnp.take_along_axis(switch_logits, pair[:, None], axis=1)[:, 0]
  kind = jnp.where((kind == SETUP) & (logit > 0.0), TARGET, kind)
  return ControlState(kind, pair, engaged)
