"""The switching controller: which frozen policy acts, per env, as a masked selection (no Python flow).

Roles are data: DEFAULT (walk), SETUP (setup_i) and TARGET (target_i) are the three entries of one
stacked `Policies` pytree (leading axis = role), so one network apply over the stack gives every
role's output and a per-env role index picks one. All three networks share a shape: the setup
policy has one extra output, the switch logit tau_phi, and the walk and target policies get the
same output column padded with a constant "never switch" logit (`with_switch_output`).

One control step for an env in role r at state s (`step_roles`):
  1. r = DEFAULT and the oracle detects an artifact      -> SETUP   (the paper: detected -> setup)
     r = TARGET and tau_theta(s) (artifact passed, both
       feet in contact)                                   -> DEFAULT
  2. r = SETUP and the setup policy's tau_phi(s) > 0      -> TARGET  (it acts from s on)
The same function serves training (rollouts through the controller) and evaluation.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from mjx_setup import networks

DEFAULT, SETUP, TARGET = 0, 1, 2
ROLES = ("default", "setup", "target")
NEVER_SWITCH_LOGIT = -20.0


class Policies(NamedTuple):
  """(normalizer, params) of the three roles, each leaf stacked with a leading axis of 3."""
  normalizer: Any
  params: Any


def stack(default, setup, target) -> Policies:
  """Policies from three (normalizer, params) pairs of identical structure and shapes."""
  pairs = (default, setup, target)
  shapes = [jax.tree.map(jnp.shape, p) for p in pairs]
  for role, shape in zip(ROLES, shapes):
    if jax.tree.structure(shape) != jax.tree.structure(shapes[1]) or shape != shapes[1]:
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
  """Every role's raw network output for a batch: (3, batch, outputs)."""
  return jax.vmap(apply_fn, in_axes=(0, 0, None))(policies.normalizer, policies.params, obs)


def select(per_role, role):
  """Per env, the entry of `per_role` (3, batch, ...) of its role (batch,): the masked selection.
  An index, not a weighted sum: a NaN or inf in a role that does not act cannot reach the action
  (0 * NaN is NaN)."""
  index = role.reshape((1, -1) + (1,) * (per_role.ndim - 2))
  return jnp.take_along_axis(per_role, index, axis=0)[0]


def step_roles(role, detected, terminated, switch_logit):
  """The role that acts now (see the module docstring); all arguments are per env."""
  role = jnp.where((role == DEFAULT) & detected, SETUP, role)
  role = jnp.where((role == TARGET) & terminated, DEFAULT, role)
  return jnp.where((role == SETUP) & (switch_logit > 0.0), TARGET, role)
