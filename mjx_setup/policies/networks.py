"""PPO networks that see the 51-d state and the 48x48 depth image, in Brax's `PPONetworks` contract.

Depth encoder, chosen by measurement on the 2-core CPU (DESIGN.md section 3, forward+backward of a
4096 batch): Brax's default vision CNN ~1.9k images/s would cap PPO near a few hundred env steps/s;
4x4 average pooling then a dense layer ~145k images/s. So each network pools the image to 12x12
(a pixel per ~4.6 degrees, enough to see a 0.3 m block edge two steps ahead), encodes it with one
dense layer to `depth_features`, and concatenates that with the normalised state before its MLP.
(PPO training hands the networks the pooled image and builds them with depth_pool 1: the same
params and numbers.)
Policy and value have their own encoders (no shared parameters, as in Brax's PPO).

Observation normalisation is Brax's running mean/std on "state" only (Brax leaves "pixels/" keys
unnormalised); depth pixels are in [0, 1] and are centred here.
"""
from __future__ import annotations

import functools
from typing import Sequence

import jax
import jax.numpy as jnp
from brax.training import distribution
from brax.training import networks as brax_networks
from brax.training import types
from brax.training.agents.ppo import networks as ppo_networks
from flax import linen

from mjx_setup.sim import depth as depth_lib

STATE_KEY, DEPTH_KEY = "state", "pixels/depth"
MIN_STD = 0.001   # the tanh-Gaussian's smallest std (Brax's default)


def average_pool(depth, p: int):
  """(..., H, W, C) -> (..., H/p * W/p * C): the mean of each p x p block (rows, then columns),
  flattened. PPO pools every sample ~9 times, so training's env hands out the block means already
  (training/ppo.py) and its networks pool with p = 1."""
  blocks = depth_lib.block_means(depth, p)
  return blocks.reshape(blocks.shape[:-3] + (-1,))


class StateDepthMLP(linen.Module):
  """MLP over [normalised state, dense(pooled depth)]."""
  layer_sizes: Sequence[int]
  depth_pool: int
  depth_features: int

  @linen.compact
  def __call__(self, state, depth):
    pooled = average_pool(depth, self.depth_pool)
    features = linen.swish(linen.Dense(self.depth_features, name="depth_encoder")(2.0 * pooled - 1.0))
    return brax_networks.MLP(layer_sizes=list(self.layer_sizes), activation=linen.swish,
                             kernel_init=jax.nn.initializers.lecun_uniform())(
                                 jnp.concatenate([state, features], axis=-1))


def _network(module: StateDepthMLP, observation_size, preprocess_observations_fn, squeeze: bool):
  def apply(processor_params, params, obs):
    state = preprocess_observations_fn(
        obs[STATE_KEY], brax_networks.normalizer_select(processor_params, STATE_KEY))
    out = module.apply(params, state, obs[DEPTH_KEY])
    return jnp.squeeze(out, axis=-1) if squeeze else out

  def init(key):
    return module.init(key, jnp.zeros((1,) + tuple(observation_size[STATE_KEY])),
                       jnp.zeros((1,) + tuple(observation_size[DEPTH_KEY])))

  return brax_networks.FeedForwardNetwork(init=init, apply=apply)


def make_ppo_networks(observation_size, action_size: int,
                      preprocess_observations_fn: types.PreprocessObservationFn = types.identity_observation_preprocessor,
                      policy_hidden_layer_sizes: Sequence[int] = (128, 128, 128),
                      value_hidden_layer_sizes: Sequence[int] = (256, 256, 256),
                      depth_pool: int = 4, depth_features: int = 32,
                      switch_output: bool = False) -> ppo_networks.PPONetworks:
  """Policy (tanh-Gaussian over torques) and value networks on {"state", "pixels/depth"}.

  `switch_output` adds one policy output after the distribution's parameters: the setup policy's
  switch logit tau_phi (controller.py); the stacked roles all use this shape.
  """
  for key in (STATE_KEY, DEPTH_KEY):
    if key not in observation_size:
      raise ValueError(f"observation needs a {key!r} entry, got {sorted(observation_size)}")
  action_dist = distribution.NormalTanhDistribution(event_size=action_size, min_std=MIN_STD)
  policy = StateDepthMLP(tuple(policy_hidden_layer_sizes) + (action_dist.param_size + int(switch_output),),
                         depth_pool, depth_features)
  value = StateDepthMLP(tuple(value_hidden_layer_sizes) + (1,), depth_pool, depth_features)
  return ppo_networks.PPONetworks(
      policy_network=_network(policy, observation_size, preprocess_observations_fn, squeeze=False),
      value_network=_network(value, observation_size, preprocess_observations_fn, squeeze=True),
      parametric_action_distribution=action_dist)


def layer_names(params) -> list:
  """The MLP's dense layers of StateDepthMLP params, input to output."""
  return sorted(params["params"]["MLP_0"], key=lambda n: int(n.split("_")[-1]))


def output_layer(params) -> dict:
  """The output layer ({"kernel", "bias"}) of StateDepthMLP params."""
  return params["params"]["MLP_0"][layer_names(params)[-1]]


def with_output_layer(params, kernel, bias):
  """StateDepthMLP params with the output layer's kernel and bias replaced."""
  mlp = params["params"]["MLP_0"]
  last = layer_names(params)[-1]
  return {**params, "params": {**params["params"],
                               "MLP_0": {**mlp, last: {"kernel": kernel, "bias": bias}}}}


def factory(policy_hidden, value_hidden, depth_pool=4, depth_features=32):
  """A `network_factory` for brax...ppo.train."""
  return functools.partial(make_ppo_networks, policy_hidden_layer_sizes=tuple(policy_hidden),
                           value_hidden_layer_sizes=tuple(value_hidden), depth_pool=depth_pool,
                           depth_features=depth_features)
