"""A trained walk or target policy on disk: its run config, its (normalizer, policy, value) params
(with the untrained structure a checkpoint must match) and its inference function.

train.py writes these checkpoints (training/ppo.py); evaluation, export, setup training and the
switching system read them here.
"""
from __future__ import annotations

from typing import Optional

import jax
import ml_collections
from brax.training.agents.ppo import networks as ppo_networks

from mjx_setup.policies import checkpoints
from mjx_setup.policies import networks
from mjx_setup.sim import env as env_lib


LATEST = "latest"   # a run's newest checkpoint
BEST = "best"   # the params of the best evaluation so far (eval/episode_success), same format


def network_factory(cfg: ml_collections.ConfigDict, depth_pool: Optional[int] = None):
  """The networks of PPO config `cfg`; `depth_pool` overrides its pooling (training's env pools
  the image already: training/ppo.py)."""
  return networks.factory(cfg.policy_hidden, cfg.value_hidden,
                          cfg.depth_pool if depth_pool is None else depth_pool, cfg.depth_features)


def observation_normalizer(cfg):
  """Brax's running-statistics normaliser of a run config (or none)."""
  from brax.training.acme import running_statistics
  if cfg.ppo.normalize_observations:
    return running_statistics.normalize
  return lambda x, y: x


def initial_params(cfg: ml_collections.ConfigDict, env=None):
  """Untrained (normalizer, policy, value) of the configured network, built as Brax's ppo.train
  builds them (running statistics of the non-pixel observations, the networks' init): the
  structure, shapes and dtypes a checkpoint of this config must have."""
  import jax.numpy as jnp
  from brax.training.acme import running_statistics
  env = env or env_lib.BipedEnv(cfg.env)
  nets = network_factory(cfg.ppo)(env.observation_size, env.action_size,
                                  preprocess_observations_fn=observation_normalizer(cfg))
  k_policy, k_value = jax.random.split(jax.random.PRNGKey(int(cfg.ppo.seed)))
  obs = {k: jax.ShapeDtypeStruct(tuple(v)[-1:], jnp.float32)
         for k, v in env.observation_size.items() if not k.startswith("pixels/")}
  return (running_statistics.init_state(obs), nets.policy_network.init(k_policy),
          nets.value_network.init(k_value))


def checkpoint_config(path) -> ml_collections.ConfigDict:
  """The run config stored in a checkpoint's manifest."""
  return ml_collections.ConfigDict(checkpoints.read_manifest(path)["config"])


def load_params(path):
  """((normalizer, policy, value), run config, manifest) of a checkpoint directory from `train`."""
  manifest = checkpoints.read_manifest(path)
  cfg = checkpoint_config(path)
  env = env_lib.BipedEnv(cfg.env)
  return checkpoints.load(path, like=initial_params(cfg, env)), cfg, manifest


def load_policy(path, deterministic: bool = True):
  """(policy(obs, key) -> action, run config, manifest) from a checkpoint directory of `train`."""
  params, cfg, manifest = load_params(path)
  env = env_lib.BipedEnv(cfg.env)
  nets = network_factory(cfg.ppo)(env.observation_size, env.action_size,
                                  preprocess_observations_fn=observation_normalizer(cfg))
  make_policy = ppo_networks.make_inference_fn(nets)
  inference = make_policy((params[0], params[1]), deterministic=deterministic)
  return (lambda obs, key: inference(obs, key)[0]), cfg, manifest
